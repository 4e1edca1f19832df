import os
import sys

_SRC = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))
for pkg in ('uav_dynamics_sim', 'isac_beamformer', 'isac_planner'):
    p = os.path.join(_SRC, pkg)
    if p not in sys.path:
        sys.path.insert(0, p)
# the shared independent checks (flyable.py) of this directory, under --import-mode=importlib
_HERE = os.path.dirname(os.path.abspath(__file__))
if _HERE not in sys.path:
    sys.path.insert(0, _HERE)

import pytest  # noqa: E402


@pytest.fixture(scope='module')
def scn():
    """The `quick` scenario (10 s, 10 slots): the scenario of the test_plan*.py modules' plans."""
    from isac_common.scenario import load_scenario
    return load_scenario('quick')
