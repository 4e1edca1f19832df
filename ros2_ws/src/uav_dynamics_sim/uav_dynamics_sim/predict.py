"""Feed-forward prediction of the rest of a slot from a measured state (pure functions, no ROS).

The online beamformer designs the beams of a slot over the path the vehicle is expected to fly in
it: the model ((13) 3-DoF or (36) 6-DoF) rolled out by RK4 from the measured state with the plan's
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


def state_from_measurement(nx: int, position: np.ndarray, velocity: np.ndarray,
                           euler: np.ndarray | None = None, euler_rates: np.ndarray | None = None) -> np.ndarray:
    """Model state from a measurement: 3-DoF (x, y, vx, vy) (nx = 4) or the 6-DoF state (33)
    (x, y, vx, vy, roll, pitch, yaw, roll rate, pitch rate, yaw rate) (nx = 10)."""
    x = np.concatenate([np.asarray(position, float).reshape(2), np.asarray(velocity, float).reshape(2)])
    if nx == 4:
        return x
    if nx != 10:
        raise ValueError(f'unknown state size {nx}')
    e = np.zeros(3) if euler is None else np.asarray(euler, float).reshape(3)
    r = np.zeros(3) if euler_rates is None else np.asarray(euler_rates, float).reshape(3)
    return np.concatenate([x, e, r])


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
