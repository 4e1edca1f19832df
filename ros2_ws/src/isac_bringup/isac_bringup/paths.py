"""Where isac_bringup's shipped files are (isac_common.share: the installed share directory, or the
source tree)."""
from __future__ import annotations

from pathlib import Path

from isac_common.share import mission_params_path, share_dir

__all__ = ['config_dir', 'mission_params_path']


def config_dir() -> Path:
    """``share/isac_bringup/config`` of the install, else ``config/`` of the source tree."""
    return share_dir('isac_bringup') / 'config'
