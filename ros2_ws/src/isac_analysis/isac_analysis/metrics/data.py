"""A recorded mission as plain arrays (:class:`MissionData`, :class:`Series`) and the one time
convention (:func:`time_alignment`, :func:`mission_time`; see :mod:`isac_analysis.metrics`)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from isac_common.simtime import SIM_TIME_OFFSET_S


DEFAULT_T0_S = SIM_TIME_OFFSET_S   # sim time of plan start unless the bag says otherwise


@dataclass
class Series:
    """Samples of one topic: sim-time header stamps [s], bag receive times [s], values."""

    stamp_s: np.ndarray
    recv_s: np.ndarray
    values: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Samples in sim-time order: a bag holds them in the order they were received, which a
        # loaded machine can permute (the "last" sample must be the last in time, not in arrival).
        self.stamp_s = np.asarray(self.stamp_s, dtype=float)
        self.recv_s = np.asarray(self.recv_s, dtype=float)
        if self.stamp_s.size > 1 and np.any(np.diff(self.stamp_s) < 0):
            order = np.argsort(self.stamp_s, kind='stable')
            self.stamp_s, self.recv_s = self.stamp_s[order], self.recv_s[order]
            self.values = {k: np.asarray(v)[order] for k, v in self.values.items()}

    def __len__(self) -> int:
        return len(self.stamp_s)


@dataclass
class MissionData:
    """Everything the metrics and figures need, as plain arrays; None where missing."""

    scenario: dict[str, Any] | None = None
    waypoints: dict[str, Any] | None = None         # scheme, t (K,), position (K,3)
    schedule: dict[str, Any] | None = None          # scheme, start, end, wsr, user_rates, target_gains
    odometry: Series | None = None                  # position (L,3), velocity (L,3)
    rates: Series | None = None                     # wsr (L,), user_rates (L,M)
    gains: Series | None = None                     # gains (L,J), thresholds (L,J)
    flight_status: list[dict[str, Any]] = field(default_factory=list)
    planner_status: list[dict[str, Any]] = field(default_factory=list)
    beams_in_force: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)   # slot -> (W, G_d)
    sensing_tasks: list[dict[str, Any]] = field(default_factory=list)   # isac/sensing/tasks: stamp_s, tasks
    counts: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    # isac/world/users (issue 26), one row per message, users carried forward: stamp (L, M) sim
    # time of each user's sample, present (L, M), positions / velocities (L, M, 2); None if absent
    world_users: dict[str, np.ndarray] | None = None
    # isac/users (issue 26), one row per report: receipt and report stamps (R,) sim time, user (R,),
    # present (R,), positions (R, 2); None if absent
    user_reports: dict[str, np.ndarray] | None = None


# --------------------------------------------------------------------------- time
def time_alignment(data: MissionData) -> tuple[float, str]:
    """Sim time ``T0`` of plan start and how it was found (see module docstring)."""
    for st in reversed(data.flight_status):
        if st['state'] in ('flying', 'complete', 'aborted') and math.isfinite(st['t']):
            return st['stamp_s'] - st['t'], f"FlightStatus '{st['state']}' (stamp - t)"
    return DEFAULT_T0_S, f'default (plan start at sim time {DEFAULT_T0_S:g} s)'


def mission_time(stamp_s: np.ndarray, t0: float) -> np.ndarray:
    """Mission time [s from plan start] of sim-time stamps."""
    return np.asarray(stamp_s, dtype=float) - t0
