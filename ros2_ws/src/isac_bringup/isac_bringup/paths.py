"""Where isac_bringup's shipped files are: the installed share directory, or the source tree."""
from __future__ import annotations

from pathlib import Path


def config_dir() -> Path:
    """``share/isac_bringup/config`` of the install (ament index), else ``config/`` of the source tree."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('isac_bringup')) / 'config'
    except Exception:  # running from the source tree
        return Path(__file__).resolve().parents[1] / 'config'


def mission_params_path() -> Path:
    """The default params of every mission (one YAML, ``node_name: ros__parameters:``)."""
    return config_dir() / 'mission.yaml'
