"""Demonstration references for tests, benchmarks and demos (a circle, a corner), with the trim
attitude of (36) from the controller's inversion.  Plain Python (no rclpy)."""
from __future__ import annotations

from typing import Optional

import numpy as np

from .controller import trim_attitude
from .reference import Reference
from isac_common.vehicle import VehicleParams

__all__ = ['circle_reference', 'corner_reference']


def circle_reference(radius: float, speed: float, duration: float, center=(0.0, 0.0), yaw: float = 0.0,
                     params: Optional[VehicleParams] = None, dt: float = 0.01, phase: float = 0.0) -> Reference:
    """Counter-clockwise circle at constant speed with the trim attitude of (36) at fixed yaw."""
    params = params or VehicleParams()
    t = np.arange(int(round(duration / dt)) + 1) * dt
    w = speed / radius
    th = phase + w * t
    pos = np.column_stack([center[0] + radius * np.cos(th), center[1] + radius * np.sin(th)])
    vel = np.column_stack([-speed * np.sin(th), speed * np.cos(th)])
    acc = np.column_stack([-speed * w * np.cos(th), -speed * w * np.sin(th)])
    roll, pitch, _ = trim_attitude(acc, vel, yaw, params)
    att = np.column_stack([roll, pitch, np.full_like(roll, yaw)])
    return Reference(t, pos, vel, acc, att)


def corner_reference(speed: float, leg_before: float, leg_after: float, start=(0.0, 0.0), yaw: float = 0.0,
                     params: Optional[VehicleParams] = None, dt: float = 0.01) -> Reference:
    """Straight leg along +x, then an instantaneous 90-degree left corner onto +y, constant speed.
    The reference attitude is the trim of each leg (a step at the corner)."""
    params = params or VehicleParams()
    t1 = leg_before / speed
    T = t1 + leg_after / speed
    t = np.arange(int(round(T / dt)) + 1) * dt
    before = t <= t1
    pos = np.where(before[:, None], np.column_stack([start[0] + speed * t, np.full_like(t, start[1])]),
                   np.column_stack([np.full_like(t, start[0] + leg_before), start[1] + speed * (t - t1)]))
    vel = np.where(before[:, None], [speed, 0.0], [0.0, speed])
    acc = np.zeros_like(vel)
    roll, pitch, _ = trim_attitude(acc, vel, yaw, params)
    att = np.column_stack([roll, pitch, np.full_like(roll, yaw)])
    return Reference(t, pos, vel, acc, att, attitude_rate=np.zeros((t.shape[0], 3)))
