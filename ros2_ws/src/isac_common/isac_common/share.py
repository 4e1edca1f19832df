"""Where a package's shipped files are (its config, layouts): the installed share directory, found
by package name through the ament index, else the package's directory in the source tree. By name,
not by import: a package below isac_bringup in the stack (isac_analysis) reads isac_bringup's
config without importing it (tests/test_architecture.py)."""
from __future__ import annotations

from pathlib import Path


def share_dir(package: str) -> Path:
    """``share/PACKAGE`` of the install, else ``ros2_ws/src/PACKAGE`` (running from the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory(package))
    except Exception:  # no install (ament index) that knows the package
        return Path(__file__).resolve().parents[2] / package


def mission_params_path() -> Path:
    """The default params of every mission: isac_bringup's ``config/mission.yaml`` (one YAML,
    ``node_name: ros__parameters:``)."""
    return share_dir('isac_bringup') / 'config' / 'mission.yaml'
