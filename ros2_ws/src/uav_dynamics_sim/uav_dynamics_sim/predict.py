"""Feed-forward prediction of the rest of a slot from a measured state (pure functions, no ROS).

The online beamformer designs the beams of a slot over the path the vehicle is expected to fly in
it: the plan's vehicle model rolled out by RK4 from the measured state (its spec's
``state_from_measurement``, :mod:`uav_dynamics_sim.vehicle_models`) with the plan's
piecewise-constant control of the slot (39) held.  Feedback of the plant's tracker and the
disturbances are not predicted: this is the open-loop (feed-forward) prediction.
"""
from __future__ import annotations

import math

import numpy as np

from .integrate import rk4_step


def quaternion_to_euler(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a unit quaternion, ZYX convention (inverse of
    :func:`uav_dynamics_sim.conversions.euler_to_quaternion`)."""
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def predict_positions(model, x0: np.ndarray, u: np.ndarray, dt: float, n_steps: int) -> np.ndarray:
    """Positions (n_steps + 1, 2) on the RK4 grid from x0 with the control u held (zero-order hold
    of (39)); row 0 is x0's position.  Raises ValueError if the rollout leaves the finite range."""
    x = np.asarray(x0, dtype=np.float64).reshape(-1)
    u = np.asarray(u, dtype=np.float64).reshape(-1)
    out = np.empty((int(n_steps) + 1, 2))
    out[0] = x[:2]
    for k in range(int(n_steps)):
        x = rk4_step(model, x, u, float(dt))
        out[k + 1] = x[:2]
    if not np.all(np.isfinite(out)):
        raise ValueError('prediction diverged (non-finite positions)')
    return out
