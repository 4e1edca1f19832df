"""A PlanResult as a :class:`isac_common.plan.Plan` (:func:`plan_of`; its waypoints and profile messages are
isac_common.plan.plan_to_messages') and as the path and beam-schedule messages, the beamformer service's
request and answer, the disturbance estimate (no rclpy import; odometry -> state is
uav_dynamics_sim.conversions.state_from_odometry)."""
from __future__ import annotations

from typing import Any, Optional

import numpy as np

from isac_beamformer.conversions import point, slot_result_from_msg, slot_to_msg
from isac_common.plan import Plan
from isac_common.scenario import Scenario


def _stamped(msg: Any, stamp: Any) -> Any:
    msg.header.stamp = stamp
    msg.header.frame_id = 'map'
    return msg


def _revision(msg: Any, res: Any) -> Any:
    """Plan revision fields (0, 0 for the initial plan; a replan's record carries its own)."""
    msg.revision = int(getattr(res, 'revision', 0))
    msg.first_slot = int(getattr(res, 'first_slot', 0))
    return msg


def plan_of(res: Any, scn: Scenario) -> Plan:
    """The :class:`isac_common.plan.Plan` of a plan record (a PlanResult, or a revision's record:
    its ``revision`` / ``first_slot``; 0, 0 for the initial plan): what the plant flies, in process
    or through :func:`isac_common.plan.plan_to_messages`."""
    tr = res.trajectory
    u = np.asarray(res.controls, dtype=float).reshape(len(res.slot_times) - 1, -1)
    return Plan(scheme=res.scheme, t=np.asarray(tr.t, dtype=float), position=np.asarray(tr.position, dtype=float),
                velocity=np.asarray(tr.velocity, dtype=float), acceleration=np.asarray(tr.acceleration, dtype=float),
                attitude=np.asarray(tr.attitude, dtype=float), model=res.model,
                slot_times=np.asarray(res.slot_times, dtype=float), controls=u,
                initial_state=np.asarray(res.initial_state, dtype=float),
                integration_step_s=float(scn.vehicle_params().integration_step_s),
                revision=int(getattr(res, 'revision', 0)), first_slot=int(getattr(res, 'first_slot', 0)),
                beams=getattr(res, 'beams', None), boundaries=getattr(res, 'waypoints', None))


def path_msg(plan: Plan, scn: Scenario, stamp: Any) -> Any:
    """nav_msgs/Path of the plan's waypoint positions (at the scenario's altitude)."""
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    m = _stamped(Path(), stamp)
    for x, y in plan.position:
        ps = PoseStamped()
        ps.header = m.header
        ps.pose.position = point(x, y, scn.altitude)
        ps.pose.orientation.w = 1.0
        m.poses.append(ps)
    return m


def schedule_msg(plan: Plan, scn: Scenario, stamp: Any) -> Any:
    """isac_msgs/BeamformingSchedule of the plan's beams: slot first_slot + n at its design point (the
    slot result's own position, else the slot's first boundary q_n), between its slot times."""
    from isac_msgs.msg import BeamformingSchedule
    st = np.asarray(plan.slot_times, dtype=float)
    m = BeamformingSchedule(scheme=plan.scheme)
    first = int(plan.first_slot)
    for n, b in enumerate(plan.beams or ()):
        pos = np.asarray(getattr(b, 'position', plan.boundaries[n] if plan.boundaries is not None else (0, 0)))
        s = slot_to_msg(b, first + n, pos, scn, st[n], st[n + 1])
        s.header.stamp = stamp
        s.revision = int(plan.revision)
        m.slots.append(s)
    return _revision(_stamped(m, stamp), plan)


def status_msg(p: Any, stamp: Any) -> Any:
    from isac_msgs.msg import PlannerStatus
    m = PlannerStatus(scheme=p.scheme, phase=p.phase, outer_iteration=int(p.outer),
                      inner_iteration=int(p.inner), avg_rate=float(p.avg_rate), penalty=float(p.penalty),
                      max_constraint_violation=float(p.max_constraint_violation),
                      elapsed_s=float(p.elapsed_s), converged=bool(p.converged), message=str(p.message))
    return _stamped(m, stamp)


def as_published(p: Any) -> Any:
    """``p`` (a Progress) as the node reports it: the node says 'done' only once the plan is on the
    latched topics (final_progress's 'plan published' message); a planner's 'done' before that is
    'publishing'."""
    if p.phase == 'done' and not p.message.startswith('plan published'):
        p.phase = 'publishing'
    return p


def progress_line(p: Any) -> Optional[str]:
    """The log line of a Progress, or None (the trajectory step logs its first inner iteration only)."""
    if p.phase == 'trajectory' and p.inner != 0:
        return None
    return (f'[{p.scheme}] {p.phase} outer {p.outer} inner {p.inner}: R_ave {p.avg_rate:.4f} mu {p.penalty:.3g} '
            f'violation {p.max_constraint_violation:.3g} ({p.elapsed_s:.1f} s) {p.message}')


def replan_status_msg(scheme: str, revision: int, first_slot: int, latency_s: float, outcome: str,
                      counts: dict, message: str, stamp: Any, kind: str = 'window', trigger_slot: int = -1) -> Any:
    """PlannerStatus of one receding-horizon replan (phase 'replanning') or of a rescue's trigger
    or outcome (``kind`` 'rescue': phase 'rescue', ``outer_iteration`` the trigger's slot, the
    counters the rescue's: adopted, late, failed + infeasible), or of a requested remainder
    re-plan's request or outcome (``kind`` 'remainder': phase 'remainder', the same layout with
    the remainder re-plans' counters; replan_outcome 'requested' for the request)."""
    from isac_msgs.msg import PlannerStatus
    rescue = kind in ('rescue', 'remainder')
    if rescue:
        counts = dict(counts, failed=int(counts.get('failed', 0)) + int(counts.get('infeasible', 0)))
    m = PlannerStatus(scheme=scheme, phase=kind if rescue else 'replanning', revision=int(revision),
                      outer_iteration=max(int(trigger_slot), 0) if rescue else 0, replan_first_slot=int(first_slot),
                      replan_latency_s=float(latency_s), replan_outcome=outcome,
                      replans_adopted=int(counts.get('adopted', 0)), replans_late=int(counts.get('late', 0)),
                      replans_failed=int(counts.get('failed', 0)), converged=outcome == 'adopted',
                      elapsed_s=float(latency_s), message=message)
    return _stamped(m, stamp)


def solve_request(positions: Any, warm_starts: Any, scn: Scenario, gain_margin: float | None = None,
                  slot_users: Any = None) -> Any:
    """isac_msgs/SolveBeamforming request for the slots' positions: slot paths (P, K, 2) (K
    positions per slot) or points (P, 2); the warm starts (one per slot, None for none) as
    SlotBeamforming at each slot's first position; ``gain_margin`` (PlannerOptions.gain_margin)
    the margin the slot paths' gains (12) are designed with (None: the server's default);
    ``slot_users`` (P, M, 2): each slot's user positions (users that move; None: the scenario's)."""
    from isac_msgs.msg import SlotBeamforming
    from isac_msgs.srv import SolveBeamforming
    positions = np.asarray(positions, dtype=float)
    pps = positions.shape[1] if positions.ndim == 3 else 1
    req = SolveBeamforming.Request(positions=[point(x, y, scn.altitude) for x, y in positions.reshape(-1, 2)],
                                   positions_per_slot=pps)
    if gain_margin is not None:
        req.gain_margin = float(gain_margin)
    if slot_users is not None:
        u = np.asarray(slot_users, dtype=float)
        if u.shape != (positions.shape[0], scn.num_users, 2):
            raise ValueError(f'slot_users: expected ({positions.shape[0]}, {scn.num_users}, 2), got {u.shape}')
        req.slot_users = [point(x, y, 0.0) for x, y in u.reshape(-1, 2)]
    if warm_starts is not None and any(w is not None for w in warm_starts):
        req.warm_start = [slot_to_msg(w, i, positions[i].reshape(-1, 2)[0], scn) if w is not None
                          else SlotBeamforming() for i, w in enumerate(warm_starts)]
    return req


def slots_from_response(resp: Any, num_slots: int, scn: Scenario, limits: Any) -> list:
    """The slot results of a SolveBeamforming answer, validated first (it comes from the graph):
    InputError naming the field when it is not one finite slot per slot asked."""
    from isac_common import validation
    validation.solve_response(resp, num_slots, scn.num_antennas, scn.num_users, scn.num_targets, limits)
    return [slot_result_from_msg(s, scn) for s in resp.slots]


def disturbance_estimate_msg(est: Any, stamp: Any) -> Any:
    """isac_msgs/DisturbanceEstimate of a :class:`uav_dynamics_sim.disturbance_observer.ForceEstimate`
    (the odometry sample's ``stamp``): the horizontal force and its 2 x 2 covariance in the x, y
    block of the 3 x 3 one; z is not estimated (0, variance -1)."""
    from geometry_msgs.msg import Vector3
    from isac_msgs.msg import DisturbanceEstimate
    f, a, c = est.force_n, est.accel_mps2, est.covariance_n2
    cov = [float(c[0, 0]), float(c[0, 1]), 0.0, float(c[1, 0]), float(c[1, 1]), 0.0, 0.0, 0.0, -1.0]
    m = DisturbanceEstimate(force=Vector3(x=float(f[0]), y=float(f[1]), z=0.0), force_covariance=cov,
                            acceleration=Vector3(x=float(a[0]), y=float(a[1]), z=0.0), samples=int(est.samples))
    return _stamped(m, stamp)


def task_status_msg(scheme: str, task_id: int, outcome: str, first_slot: int, latency_s: float, message: str,
                    stamp: Any) -> Any:
    """PlannerStatus of one sensing-task decision (phase 'sensing_task'; recorded, so the metrics list
    refusals with their reasons): ``outer_iteration`` the task id, ``replan_outcome`` 'accepted' /
    'refused' / 'removed' / 'not_removed', ``replan_first_slot`` the adoption (or release) slot,
    ``elapsed_s`` the wall time of the decision, ``message`` the answer's reason."""
    from isac_msgs.msg import PlannerStatus
    m = PlannerStatus(scheme=scheme, phase='sensing_task', outer_iteration=int(task_id) & 0xFFFFFFFF,
                      replan_first_slot=int(first_slot), replan_outcome=outcome, elapsed_s=float(latency_s),
                      replan_latency_s=float(latency_s), converged=outcome in ('accepted', 'removed'),
                      message=message)
    return _stamped(m, stamp)
