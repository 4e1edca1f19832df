"""A test-only distribution that declares plugins (entry points of ``isac.schemes`` and
``isac.vehicle_models``), written into a folder, and the environment of a process that has it
installed: tests/test_schemes.py (toy schemes) and tests/test_vehicle_models.py (the toy model)."""
from __future__ import annotations

import os
from pathlib import Path

HELPERS = Path(__file__).resolve().parent


def write_distribution(site: Path, name: str, entry_points: str) -> Path:
    """``site/NAME-0.0.1.dist-info`` with its METADATA and ``entry_points.txt``; returns the folder."""
    d = Path(site) / f'{name.replace("-", "_")}-0.0.1.dist-info'
    d.mkdir(parents=True)
    (d / 'METADATA').write_text(f'Metadata-Version: 2.1\nName: {name}\nVersion: 0.0.1\n')
    (d / 'entry_points.txt').write_text(entry_points)
    return d


def env_with(site: Path) -> dict:
    """The environment of a process that sees the distributions in ``site`` and the helper modules
    (the plugins' code) on its path."""
    path = os.pathsep.join([str(site), str(HELPERS), os.environ.get('PYTHONPATH', '')])
    return dict(os.environ, PYTHONPATH=path, ISAC_BOOTSTRAP_QUIET='1')
