import os
import sys

_SRC = os.path.abspath(os.path.join(os.path.dirname(__file__), '..', '..'))
for pkg in ('uav_dynamics_sim', 'isac_beamformer', 'isac_planner'):
    p = os.path.join(_SRC, pkg)
    if p not in sys.path:
        sys.path.insert(0, p)
