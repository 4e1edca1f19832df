"""The plant's messages: validation of the latched plan, the flight it defines, and the odometry /
control / status messages of the flown state.  No rclpy (message classes only), so it is tested
without a graph.

The flight of a plan starts in the state its own plan starts from (the plan's vehicle model's
spec, :mod:`uav_dynamics_sim.vehicle_models`, says which):

* a control profile of a model whose state is the plant's (``plant_state``: 6-DoF, P2): its initial
  state (33), eq. (38d), flown with the profile as feed-forward against its planned trajectory;
* otherwise (P0: model-free; P1: 3-DoF) the waypoint reference's first sample: position and
  velocity of the plan (the profile's own x_hat_0 when present), attitude trimmed by the
  inversion of (36) for the plan's initial acceleration at yaw 0, with the trim's rates: a 6-DoF
  state consistent with the model's one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Optional

import numpy as np

from .controller import CascadedPidTracker, TrackerGains
from . import vehicle_models
from .reference import Reference, plan_from_profile
from isac_common.plan import Plan
from isac_common.simtime import stamp_ns
from isac_common.validation import NO_MODEL
from isac_common.vehicle import PLANT_MODEL, VehicleParams

__all__ = ['validate_waypoints', 'validate_profile', 'profile_matches', 'Flight', 'flight_from_plan',
           'euler_to_quaternion', 'stamp', 'odometry_msg', 'control_msg', 'sample_msgs', 'flight_status_msg',
           'revision_reference', 'splice_reference', 'state_from_odometry']


def stamp(t_plan: float) -> Any:
    """builtin_interfaces/Time of plan time ``t_plan`` (the sim-time convention of isac_common)."""
    from builtin_interfaces.msg import Time
    ns = stamp_ns(t_plan)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def validate_waypoints(msg: Any) -> str:
    """Empty string if the plan can be flown, else why not."""
    n = len(msg.t)
    if n < 2:
        return f'plan has {n} points; at least 2 are needed'
    for name in ('position', 'velocity', 'acceleration', 'attitude'):
        k = len(getattr(msg, name))
        if k not in (0, n) or (name == 'position' and k != n):
            return f'plan field {name} has {k} entries for {n} times'
    t = np.asarray(msg.t, dtype=float)
    if not np.all(np.isfinite(t)):
        return 'plan times contain NaN or inf'
    if not np.all(np.diff(t) > 0):
        i = int(np.argmin(np.diff(t)))
        return f'plan times are not strictly increasing (t[{i}]={t[i]}, t[{i + 1}]={t[i + 1]})'
    for name in ('position', 'velocity', 'acceleration', 'attitude'):
        values = np.array([[v.x, v.y, v.z] for v in getattr(msg, name)], dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(values)):
            return f'plan field {name} contains NaN or inf'
    return ''


def _spec(model: str) -> Optional[vehicle_models.VehicleModelSpec]:
    """The spec of a validated profile's model; None for a model-free plan."""
    return None if model == NO_MODEL else vehicle_models.get(model)


def validate_profile(msg: Any) -> str:
    """Empty string if the control profile is usable, else why not."""
    if msg.model != NO_MODEL:
        try:
            spec = vehicle_models.get(msg.model)
        except vehicle_models.VehicleModelError as exc:
            return f'control profile model {msg.model!r} is not {NO_MODEL!r} nor a vehicle model: {exc}'
        p, nu = len(msg.slot_times) - 1, spec.nu
        if p < 1 or len(msg.values) != nu * p or msg.num_controls != nu:
            return (f'{spec.id} control profile: {len(msg.slot_times)} slot times, {len(msg.values)} values, '
                    f'num_controls {msg.num_controls} (expected P+1, {nu}P, {nu})')
        if len(msg.initial_state) != spec.nx:
            return f'{spec.id} control profile: initial_state has {len(msg.initial_state)} values, expected {spec.nx}'
    for name in ('slot_times', 'values', 'initial_state'):
        if not all(math.isfinite(v) for v in getattr(msg, name)):
            return f'control profile {name} contains NaN or inf'
    if len(msg.slot_times) > 1 and not all(b > a for a, b in zip(msg.slot_times, msg.slot_times[1:])):
        return 'control profile slot_times are not strictly increasing'
    return ''


def profile_matches(profile: Any, waypoints: Any) -> bool:
    """The planner stamps the profile and the waypoints of one plan alike: that pairs them."""
    return (profile is not None and waypoints is not None
            and profile.header.stamp.sec == waypoints.header.stamp.sec
            and profile.header.stamp.nanosec == waypoints.header.stamp.nanosec)


@dataclass
class Flight:
    """What the plant flies: the controller (with its reference), the start state, the horizon."""

    tracker: CascadedPidTracker
    x0: np.ndarray
    t0: float
    horizon_s: float
    feedforward: bool
    description: str


def _reference(plan: Plan) -> Reference:
    """The waypoint reference of ``plan`` (its attitude only when not all zero: P0/P1 waypoints
    carry zeros, and the tracker then trims the attitude itself)."""
    att = plan.attitude
    has_att = att is not None and bool(np.any(att != 0.0))
    return Reference(plan.t, plan.position, plan.velocity, plan.acceleration, att if has_att else None)


def _feedforward(plan: Plan, spec: vehicle_models.VehicleModelSpec, params: VehicleParams) -> tuple[Any, Reference]:
    """(feed-forward, planned-state reference) of a profile of the plant's own state (P2: (40) rolled out)."""
    values = np.asarray(plan.controls, dtype=float).reshape(-1, spec.nu)
    step = plan.integration_step_s or params.integration_step_s
    return plan_from_profile(plan.slot_times, values, plan.initial_state, params, integration_step_s=step)


def flight_from_plan(plan: Plan, params: VehicleParams, gains: TrackerGains, use_feedforward: bool = True) -> Flight:
    """The flight of a validated plan (:class:`isac_common.plan.Plan`, e.g.
    :func:`isac_common.plan.plan_from_messages` of the waypoints and their matching profile or
    None); see the module docstring for the start states.  Raises ValueError for a plan that cannot
    be flown."""
    t = np.asarray(plan.t, dtype=float)
    spec = _spec(plan.model) if plan.has_profile else None
    own = spec is not None and spec.plant_state       # the profile's state and controls are the plant's
    if own and use_feedforward:
        ff, reference = _feedforward(plan, spec, params)
        tracker = CascadedPidTracker(params, gains, reference, ff)
        return Flight(tracker, np.asarray(plan.initial_state, dtype=float), float(t[0]), float(t[-1] - t[0]),
                      True, f'with 6-DoF feed-forward ({len(plan.controls)} slots)')
    tracker = CascadedPidTracker(params, gains, _reference(plan), None, yaw_hold=None)
    if own:
        x0 = np.asarray(plan.initial_state, dtype=float)
    else:
        x0 = tracker.reference_state(float(t[0]), yaw=0.0)
        if plan.has_profile and len(plan.initial_state) >= 4:
            x0[:4] = plan.initial_state[:4]        # the plan's own start (P1: x_hat_0 of (38d))
    return Flight(tracker, x0, float(t[0]), float(t[-1] - t[0]), False, 'with PID tracking only')


def revision_reference(plan: Plan, params: VehicleParams,
                       use_feedforward: bool = True) -> tuple[Reference, Optional[Any]]:
    """(reference, feed-forward or None) of a plan revision r > 0 (covering tau_first .. T): what
    the tracker switches to at tau_first, built as for the initial plan (a profile of the plant's
    state as feed-forward with its planned states, else the waypoints)."""
    spec = _spec(plan.model) if plan.has_profile else None
    if spec is not None and spec.plant_state and use_feedforward:
        ff, reference = _feedforward(plan, spec, params)
        return reference, ff
    return _reference(plan), None


def splice_reference(old: Reference, new: Reference, t_switch: float) -> Reference:
    """The reference in force after a switch at ``t_switch``: ``old``'s samples before it, ``new``'s
    from it on, as one reference.  For a reference without attitude (P0/P1 waypoints) the tracker
    trims the attitude along it and differentiates that for the attitude rates: on ``new`` alone the
    first samples get one-sided differences; spliced, the differences at the switch are those of a
    continuous reference (the same as the unswitched reference's where the plans agree).
    Measured: this is no cure for gale flights of the quick scenario's P1 plans, which fly at V_max
    near the tilt limit and are marginal -- replayed from recorded bags, one plan diverged only
    when switched unspliced (131 m vs 0.2 m), another diverged unswitched and spliced (183 m)
    and survived switched unspliced (0.19 m)."""
    i = int(np.searchsorted(old.t, t_switch - 1e-9))
    j = int(np.searchsorted(new.t, t_switch - 1e-9))
    if i == 0:
        return new
    return Reference(np.concatenate([old.t[:i], new.t[j:]]), np.vstack([old.position[:i], new.position[j:]]),
                     np.vstack([old.velocity[:i], new.velocity[j:]]),
                     np.vstack([old.acceleration[:i], new.acceleration[j:]]))


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the ZYX Euler angles (yaw, pitch, roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


def odometry_msg(x: np.ndarray, st: Any, altitude: float) -> Any:
    """nav_msgs/Odometry of state (33): pose in ``map`` (ENU, z = altitude), orientation from
    (roll, pitch, yaw) ZYX; twist.linear the ENU velocity, twist.angular the Euler-angle rates."""
    from nav_msgs.msg import Odometry
    odom = Odometry()
    odom.header.stamp = st
    odom.header.frame_id = 'map'
    odom.child_frame_id = 'base_link'
    odom.pose.pose.position.x = float(x[0])
    odom.pose.pose.position.y = float(x[1])
    odom.pose.pose.position.z = float(altitude)
    o = odom.pose.pose.orientation
    o.x, o.y, o.z, o.w = euler_to_quaternion(x[4], x[5], x[6])
    odom.twist.twist.linear.x = float(x[2])
    odom.twist.twist.linear.y = float(x[3])
    odom.twist.twist.angular.x = float(x[7])
    odom.twist.twist.angular.y = float(x[8])
    odom.twist.twist.angular.z = float(x[9])
    return odom


def state_from_odometry(model_id: str, odom: Any) -> np.ndarray:
    """The state of vehicle model ``model_id`` (its spec's layout, :mod:`uav_dynamics_sim.vehicle_models`)
    of a nav_msgs/Odometry of the plant: the inverse of :func:`odometry_msg` (state (33): Euler
    angles from the quaternion, their rates in twist.angular), cut to the model's entries (3-DoF:
    position and velocity).  The one odometry -> state of the product (planner's measured state,
    its disturbance observer, the online beamformer's path prediction)."""
    from .predict import quaternion_to_euler
    p, o, tw = odom.pose.pose.position, odom.pose.pose.orientation, odom.twist.twist
    return vehicle_models.get(model_id).state_from_measurement(
        [p.x, p.y], [tw.linear.x, tw.linear.y], quaternion_to_euler(o.x, o.y, o.z, o.w),
        [tw.angular.x, tw.angular.y, tw.angular.z])


def control_msg(u_applied: np.ndarray, rotor_sq: np.ndarray, saturated: bool, st: Any) -> Any:
    """isac_msgs/ControlInput: the applied (u1, u2, u3) and the rotors' xi_i^2."""
    from isac_msgs.msg import ControlInput
    ctrl = ControlInput(model=PLANT_MODEL, values=[float(v) for v in u_applied],
                        rotor_speeds_squared=[float(v) for v in rotor_sq], saturated=bool(saturated))
    ctrl.header.stamp = st
    ctrl.header.frame_id = 'base_link'
    return ctrl


def sample_msgs(sim: Any, altitude: float) -> tuple[Any, Any, Optional[Any]]:
    """(/clock, odometry, control or None before the first step) of the simulator's present state,
    stamped at its sim time; the rotors' xi_i^2 of the applied command, clipped to [0, xi_max^2]."""
    from rosgraph_msgs.msg import Clock
    st = stamp(sim.t)
    control = None
    if sim.last_output is not None:
        s = np.clip(sim.model.rotor_speeds_squared(sim.x, sim.last_applied), 0.0,
                    sim.params.max_rotor_speed_squared)
        control = control_msg(sim.last_applied, s, any(sim.last_output.saturated), st)
    return Clock(clock=st), odometry_msg(sim.x, st, altitude), control


def completion(sim: Any, goal: Any, wall_s: float, record: Any) -> tuple[float, str]:
    """(final position error |p(T) - p_F| [m], the completion message) of a flight flown whole;
    ``record`` as for :func:`flight_status_msg` (its first adoption is the initial plan)."""
    err = float(np.hypot(*(sim.x[:2] - goal)))
    return err, (f'flight complete: final position error {err:.3f} m; rotors saturated '
                 f'{sim.saturation_time_s:.3f} s; wall {wall_s:.1f} s; plan revisions adopted '
                 f'{len(record.adopted) - 1}, refused {record.refused}')


def flight_status_msg(state: str, t: float, err: float, message: str, horizon_s: float, record: Any,
                      sim: Optional[Any] = None) -> Any:
    """isac_msgs/FlightStatus at flight time ``t``: the rotor-saturation times of ``sim`` (when
    given) and the revision record ``record`` (``.revision``, ``.adopted`` [(revision, plan
    time)], ``.refused``: :class:`uav_dynamics_sim.plan_adoption.Adoptions`)."""
    from isac_msgs.msg import FlightStatus
    msg = FlightStatus(state=state, t=float(t), final_position_error_m=float(err), message=message)
    msg.horizon_s = float(horizon_s)
    if sim is not None:
        msg.saturation_time_s = sim.saturation_time_s
        msg.rotor_saturation_time_s = list(sim.rotor_saturation_time_s)
    msg.plan_revision = int(record.revision)
    msg.adopted_revisions = [int(r) for r, _ in record.adopted]
    msg.adoption_times_s = [float(a) for _, a in record.adopted]
    msg.revisions_refused = int(record.refused)
    msg.header.stamp = stamp(t)
    msg.header.frame_id = 'map'
    return msg
