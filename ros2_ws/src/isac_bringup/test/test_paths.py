"""The mission's default params file: isac_bringup (paths) and isac_analysis (the verdict's default
bounds, below isac_bringup in the stack) both read the one isac_common.share finds."""
from __future__ import annotations

from isac_common import share


def test_the_analysis_and_the_bringup_read_that_one_file() -> None:
    from isac_analysis import verdict
    from isac_bringup import paths
    assert paths.mission_params_path() == verdict.default_params_path() == share.mission_params_path()
    assert paths.config_dir() == share.mission_params_path().parent
