"""A plan cache: a plan computed once for exactly the same inputs is read back instead of planned
again (beyond the paper; for studies whose frozen/online cells fly one pre-flight plan per seed).

The planner is deterministic (Algorithm 1 has no randomness and no time-based decision, the slot
schedule is chunked independently of the worker count), so a plan is a function of its inputs:
the scenario, the planner's and the beamformer's parameters, and the code that plans.  The key is
the SHA-256 of all of them -- the scenario file as the graph reads it, the two nodes' parameter
sections, and the content of every source file of the packages that plan (isac_common,
uav_dynamics_sim, isac_beamformer, isac_planner) -- so a hit is the plan the planner would compute.
Only accepted plans are stored.  An entry is a pickle of the :class:`~isac_planner.results.PlanResult`
written by this module (atomic rename): keep the directory private, as any pickle file it loads
could run code (docs/SECURITY.md).
"""
from __future__ import annotations

import hashlib
import json
import os
import pickle
import tempfile
from pathlib import Path
from typing import Any, Iterable, Optional

PLANNING_PACKAGES = ('isac_common', 'uav_dynamics_sim', 'isac_beamformer', 'isac_planner')
SUFFIX = '.plan.pickle'


def code_digest(package_dirs: Iterable[Path]) -> str:
    """SHA-256 over the relative path and content of every .py/.yaml file under the directories."""
    h = hashlib.sha256()
    for root in package_dirs:
        root = Path(root)
        for f in sorted(p for p in root.rglob('*') if p.suffix in ('.py', '.yaml') and p.is_file()
                        and '__pycache__' not in p.parts):
            h.update(str(f.relative_to(root.parent)).encode())
            h.update(b'\0')
            h.update(f.read_bytes())
            h.update(b'\0')
    return h.hexdigest()


def planning_code_digest() -> str:
    """:func:`code_digest` of the importable planning packages (the code this process would run)."""
    import importlib
    return code_digest(Path(importlib.import_module(p).__file__).resolve().parent for p in PLANNING_PACKAGES)


def cache_key(scenario_text: str, planner_params: dict, beamformer_params: dict, digest: str) -> str:
    """The key of a plan: SHA-256 of the scenario file's text, the planner's and the beamformer's
    parameter sections (path-valued entries that name this run's files excluded) and the code digest."""
    def clean(p: dict) -> dict:
        return {k: v for k, v in sorted(p.items()) if k not in ('scenario', 'plan_cache_dir', 'plan_cache_key', 'await_status_readers')}
    blob = json.dumps({'scenario': scenario_text, 'planner': clean(planner_params),
                       'beamformer': clean(beamformer_params), 'code': digest},
                      sort_keys=True, separators=(',', ':'), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


def entry_path(cache_dir: Path, key: str) -> Path:
    return Path(cache_dir) / f'{key}{SUFFIX}'


def load(cache_dir: Path, key: str) -> Optional[Any]:
    """The cached plan of ``key``, or None (absent, unreadable or not a plan: then plan again)."""
    from .results import PlanResult
    path = entry_path(cache_dir, key)
    try:
        with path.open('rb') as fh:
            res = pickle.load(fh)
    except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError, ValueError):
        return None
    return res if isinstance(res, PlanResult) and res.success else None


def store(cache_dir: Path, key: str, res: Any) -> Optional[Path]:
    """Store an accepted plan under ``key`` (atomically: a reader sees the old entry or the new one,
    never half); None when the plan is not accepted or the directory cannot be written."""
    if not getattr(res, 'success', False):
        return None
    cache_dir = Path(cache_dir)
    try:
        cache_dir.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=cache_dir, prefix='.tmp-', suffix=SUFFIX)
        with os.fdopen(fd, 'wb') as fh:
            pickle.dump(res, fh, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(tmp, entry_path(cache_dir, key))
    except OSError:
        return None
    return entry_path(cache_dir, key)
