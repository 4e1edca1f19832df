"""The 6-DoF rigid-body model (33)-(36) as a registered vehicle model (entry point ``6dof``): the
plant's own vehicle, so a 6-DoF plan is flown with its controls as feed-forward from its initial
state, and the planner bounds its rotor speeds (38a-c).

State (33) (x, y, vx, vy, roll, pitch, yaw and their rates), controls (34) (u1, u2, u3) [rad^2/s^2].
"""
from __future__ import annotations

from ..models import SixDofModel
from . import ATTITUDE, ATTITUDE_RATES, POSITION_VELOCITY, VehicleModelSpec

SPEC = VehicleModelSpec(
    id=SixDofModel.name, description='6-DoF rigid body (36)', state=POSITION_VELOCITY + ATTITUDE + ATTITUDE_RATES,
    controls=('u1', 'u2', 'u3'), make=SixDofModel, plant_state=True)
