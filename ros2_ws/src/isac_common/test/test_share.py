"""isac_common.share: a package's shipped files by package name, installed or from the source tree;
the mission's default params file found there is the repository's isac_bringup/config/mission.yaml
(isac_bringup/test/test_paths.py: the bringup and the analysis read that one file)."""
from __future__ import annotations

from pathlib import Path

import yaml

from isac_common import share

SRC = Path(__file__).resolve().parents[2]          # ros2_ws/src
SOURCE_CONFIG = SRC / 'isac_bringup' / 'config' / 'mission.yaml'


def test_the_mission_params_are_the_source_trees_config_installed_or_not(monkeypatch) -> None:
    installed = share.mission_params_path()
    assert installed.is_file()
    assert yaml.safe_load(installed.read_text()) == yaml.safe_load(SOURCE_CONFIG.read_text())
    # without an ament index that knows the package: the source tree's own directory
    monkeypatch.setenv('AMENT_PREFIX_PATH', '')
    assert share.share_dir('isac_bringup') == SRC / 'isac_bringup'
    assert share.mission_params_path() == SOURCE_CONFIG
