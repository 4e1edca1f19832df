"""The mission's default params file is found in one place by both packages that read it:
isac_bringup (paths.mission_params_path) and isac_analysis, which sits below isac_bringup and
looks it up by package name (verdict.default_params_path)."""
from __future__ import annotations

from pathlib import Path

import yaml

from isac_analysis import verdict
from isac_bringup import paths

SOURCE_CONFIG = Path(__file__).resolve().parents[1] / 'config' / 'mission.yaml'


def test_analysis_reads_the_same_mission_yaml_as_bringup() -> None:
    ours, theirs = paths.mission_params_path(), verdict.default_params_path()
    assert ours.is_file() and theirs.is_file()
    assert ours.resolve() == theirs.resolve()
    # the same content as the source tree's config (a symlink install, or a copy of it)
    assert yaml.safe_load(theirs.read_text()) == yaml.safe_load(SOURCE_CONFIG.read_text())
