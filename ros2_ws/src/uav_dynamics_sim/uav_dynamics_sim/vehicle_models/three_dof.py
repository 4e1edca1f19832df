"""The 3-DoF point-mass model (13) as a registered vehicle model (entry point ``3dof``).

State (x, y, vx, vy), controls (chi, delta): attack angle and heading.  The plant flies its
waypoints (a 3-DoF plan is not the plant's state): PID tracking from the trimmed state with the
plan's position and velocity.
"""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

from ..models import ThreeDofModel
from . import POSITION_VELOCITY, VehicleModelSpec

# The initial guess never starts from chi = 0 (the heading delta of a level vehicle is undefined).
CHI_FLOOR = 0.05


def _scale(model: Any) -> np.ndarray:
    """chi in units of chi_max, delta in radians."""
    return np.array([float(model.control_upper[0]), 1.0])


def _invert(model: Any, vel: np.ndarray, acc: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(chi, delta) per row that realise the acceleration plus drag in (13), chi in [CHI_FLOOR,
    upper[0]], delta unwrapped along the rows."""
    p = model.params
    req = acc + p.k_d * np.abs(vel) * vel / p.mass
    chi = np.clip(np.arctan(np.linalg.norm(req, axis=1) / p.g), CHI_FLOOR, upper[0])
    delta = np.unwrap(np.arctan2(req[:, 1], req[:, 0]))
    return np.column_stack([chi, delta])


def _shift(model: Any, u: np.ndarray, da: np.ndarray, chi_hi: Optional[float]) -> np.ndarray:
    """g tan(chi') (cos delta', sin delta') = g tan(chi) (cos delta, sin delta) + da, chi' clipped to
    [chi_min, chi_hi] (None: chi_max), delta' the nearest angle to delta."""
    g = model.params.g
    top = model.control_upper[0] if chi_hi is None else chi_hi
    chi, delta = u[:, 0], u[:, 1]
    b = g * np.tan(chi)[:, None] * np.column_stack([np.cos(delta), np.sin(delta)]) + da[None, :]
    chi_new = np.clip(np.arctan(np.hypot(b[:, 0], b[:, 1]) / g), model.control_lower[0], top)
    d = np.arctan2(b[:, 1], b[:, 0])
    delta_new = delta + (d - delta + np.pi) % (2.0 * np.pi) - np.pi
    return np.column_stack([chi_new, delta_new])


SPEC = VehicleModelSpec(
    id=ThreeDofModel.name, description='3-DoF point mass (13)', state=POSITION_VELOCITY, controls=('chi', 'delta'),
    make=ThreeDofModel, tilt_control=0, control_scale=_scale, invert=_invert, shift=_shift)
