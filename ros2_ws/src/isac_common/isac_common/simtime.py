"""The mission's sim-time convention, shared by every node and the analysis.

The plant publishes ``/clock``; plan time 0 is sim time ``SIM_TIME_OFFSET_S`` (rclpy reads a
zero time as "unset"), so a header stamp ``s`` [s] is plan time ``s - SIM_TIME_OFFSET_S``.
"""
from __future__ import annotations

import math
from typing import Any

SIM_TIME_OFFSET_S = 1.0


def stamp_ns(t_plan: float) -> int:
    """Sim time [ns] of plan time ``t_plan`` [s]."""
    return int(round((t_plan + SIM_TIME_OFFSET_S) * 1e9))


def plan_time(stamp: Any) -> float:
    """Plan time [s] of a builtin_interfaces/Time header stamp."""
    return stamp.sec + 1e-9 * stamp.nanosec - SIM_TIME_OFFSET_S


def slot_of(t_plan: float, slot_duration_s: float, num_slots: int) -> int:
    """Index of the slot in force at plan time ``t_plan`` (the last slot at and after T)."""
    return max(0, min(int(math.floor(t_plan / slot_duration_s + 1e-9)), num_slots - 1))
