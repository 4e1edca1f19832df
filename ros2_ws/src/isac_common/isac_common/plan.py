"""The plan as one plain record (no rclpy): what the latched plan topics ``isac/plan/waypoints`` and
``isac/plan/control_profile`` carry of a plan or a revision, with the one conversion to those
messages (:func:`plan_to_messages`) and the one back (:func:`plan_from_messages`).  In-process code
(the plant's flight, benches, tests) passes :class:`Plan` objects; only the graph carries messages.

A revision r > 0 covers the slots first_slot .. P-1 (docs/ARCHITECTURE.md, "Revision contract"):
waypoints from tau_first, ``slot_times`` tau_first .. tau_P, ``initial_state`` the predicted state
at tau_first, ``controls`` the piecewise-constant controls (39) of those slots.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

import numpy as np

from .validation import NO_MODEL

__all__ = ['Plan', 'plan_to_messages', 'plan_from_messages']


@dataclass
class Plan:
    """A plan (revision 0) or a revision: the waypoint reference and the control profile.

    ``velocity`` / ``acceleration`` (n, 2) and ``attitude`` (n, 3) are None when the waypoints
    carry none; ``model`` is a vehicle model id or ``'none'`` (P0: no controls, ``controls``
    (P', 0)); ``has_profile`` False for waypoints that fly without a profile (the plant's
    profile wait ran out)."""

    scheme: str
    t: np.ndarray                          # (n,) waypoint times [s of plan time]
    position: np.ndarray                   # (n, 2)
    velocity: Optional[np.ndarray]
    acceleration: Optional[np.ndarray]
    attitude: Optional[np.ndarray]         # (n, 3) roll, pitch, yaw
    model: str = NO_MODEL
    slot_times: np.ndarray = field(default_factory=lambda: np.zeros(0))      # (P' + 1,)
    controls: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))   # (P', nu)
    initial_state: np.ndarray = field(default_factory=lambda: np.zeros(0))
    integration_step_s: float = 0.0        # 0: the vehicle's default
    revision: int = 0
    first_slot: int = 0
    stamp: Any = None                      # builtin_interfaces/Time of its messages (pairs them)
    has_profile: bool = True
    # the planner's side only (its BeamformingSchedule: isac_planner.conversions.schedule_msg, which
    # needs the scenario and isac_beamformer's slot conversion): each slot's beams (P' slot results,
    # (w, G_d) of (3)) and the slot boundaries' positions q_n (P' + 1, 2) or None
    beams: Optional[list] = None
    boundaries: Optional[np.ndarray] = None


def _vectors(rows: Any, n: int) -> list:
    from geometry_msgs.msg import Vector3
    if rows is None:
        return []
    if n == 2:
        return [Vector3(x=float(a), y=float(b), z=0.0) for a, b in rows]
    return [Vector3(x=float(a), y=float(b), z=float(c)) for a, b, c in rows]


def plan_to_messages(plan: Plan, altitude: float, stamp: Any) -> tuple[Any, Any]:
    """(isac_msgs/Waypoints, isac_msgs/ControlProfile) of ``plan``, both stamped ``stamp`` in ``map``
    (the plant pairs them by it), positions at ``altitude``."""
    from geometry_msgs.msg import Point
    from isac_msgs.msg import ControlProfile, Waypoints
    wp = Waypoints(scheme=plan.scheme, t=[float(v) for v in plan.t])
    wp.position = [Point(x=float(x), y=float(y), z=float(altitude)) for x, y in plan.position]
    wp.velocity = _vectors(plan.velocity, 2)
    wp.acceleration = _vectors(plan.acceleration, 2)
    wp.attitude = _vectors(plan.attitude, 3)
    model = plan.model
    u = np.asarray(plan.controls, dtype=float).reshape(len(plan.slot_times) - 1, -1)
    prof = ControlProfile(model=model, slot_times=[float(v) for v in plan.slot_times],
                          num_controls=int(u.shape[1]) if model != NO_MODEL else 0,
                          values=u.ravel().tolist() if model != NO_MODEL else [],
                          initial_state=[float(v) for v in plan.initial_state],
                          integration_step_s=float(plan.integration_step_s))
    for m in (wp, prof):
        m.header.stamp, m.header.frame_id = stamp, 'map'
        m.revision, m.first_slot = int(plan.revision), int(plan.first_slot)
    return wp, prof


def _rows(vs: Any, n: int) -> Optional[np.ndarray]:
    if not len(vs):
        return None
    return np.array([[v.x, v.y] if n == 2 else [v.x, v.y, v.z] for v in vs], dtype=float)


def plan_from_messages(wp: Any, profile: Optional[Any] = None) -> Plan:
    """The :class:`Plan` of (validated) waypoints and their matching control profile (None: the
    waypoints fly alone: no model, no controls, no initial state)."""
    plan = Plan(scheme=wp.scheme, t=np.asarray(wp.t, dtype=float),
                position=np.array([[p.x, p.y] for p in wp.position], dtype=float),
                velocity=_rows(wp.velocity, 2), acceleration=_rows(wp.acceleration, 2),
                attitude=_rows(wp.attitude, 3), revision=int(wp.revision), first_slot=int(wp.first_slot),
                stamp=wp.header.stamp, has_profile=profile is not None)
    if profile is None:
        return plan
    p = max(len(profile.slot_times) - 1, 0)
    nu = int(profile.num_controls) if profile.model != NO_MODEL else 0
    plan.model = profile.model
    plan.slot_times = np.asarray(profile.slot_times, dtype=float)
    plan.controls = np.asarray(profile.values, dtype=float).reshape(p, nu) if nu else np.zeros((p, 0))
    plan.initial_state = np.asarray(profile.initial_state, dtype=float)
    plan.integration_step_s = float(profile.integration_step_s)
    return plan
