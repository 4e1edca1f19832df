"""The user positions a plan assumes in each slot (beyond the paper: users that move).

The paper's users are fixed (Scenario.users).  A scenario with ``user_tracks`` (isac_common.world:
the scenario's own world, e.g. the oracle's true tracks) makes every user position a function of
time; the plan then evaluates slot n's rates (11) -- in the trajectory step (P2.7), the beamforming
step (P2.2) and the per-slot beam selection of Algorithm 1 -- at the users' positions at the slot's
midpoint t_n = (n + 1/2) T / P.  One position per slot is what the beams are designed for (they are
held over the slot); at walking speed a user moves 0.4 m in a half slot of the paper scenario, at
15 m/s 3.75 m, against beams whose footprint at 100 m altitude is tens of metres wide.

This module is the one place that turns tracks into per-slot users; ``None`` everywhere means the
scenario's fixed users, bit-identical to the paper's path.
"""
from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np

from isac_common.scenario import Scenario


def slot_mid_times(scn: Scenario, first_slot: int = 0, num_slots: Optional[int] = None) -> np.ndarray:
    """Plan times [s] of the midpoints of slots first_slot .. first_slot + num_slots - 1."""
    n = scn.num_slots - first_slot if num_slots is None else int(num_slots)
    return (first_slot + np.arange(n) + 0.5) * scn.slot_duration_s


def planning_users(scn: Scenario, first_slot: int = 0, num_slots: Optional[int] = None,
                   slot_duration_s: Optional[float] = None) -> Optional[np.ndarray]:
    """(P', M, 2) user positions at the midpoints of the slots (the scenario's user_tracks); None
    when the scenario's users are fixed.  ``first_slot``/``num_slots``/``slot_duration_s`` select
    a window of a longer plan (receding replans: the window scenario's own clock starts at its
    first slot, the tracks' at take-off)."""
    tracks = tuple(getattr(scn, 'user_tracks', ()) or ())
    if not tracks:
        return None
    ts = scn.slot_duration_s if slot_duration_s is None else float(slot_duration_s)
    n = scn.num_slots - first_slot if num_slots is None else int(num_slots)
    t = (first_slot + np.arange(n) + 0.5) * ts
    return np.stack([np.asarray(tr.position(t), dtype=float).reshape(n, 2) for tr in tracks], axis=1)


def with_slot_users(scn: Scenario, users: Optional[np.ndarray], slot: int) -> Scenario:
    """``scn`` with slot ``slot``'s users (the reference model's view of one slot); ``scn`` itself
    for fixed users."""
    if users is None:
        return scn
    u = np.array(users[slot], dtype=float)
    u.setflags(write=False)
    return dataclasses.replace(scn, users=u, user_tracks=())
