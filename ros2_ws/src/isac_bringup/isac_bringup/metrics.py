"""Mission metrics from the arrays of a recorded mission (no ROS, no bag I/O).

Time convention (one place: :func:`time_alignment`)
    Header stamps of the mission nodes are **sim time**, and sim time ``T0`` (1.0 s by
    default: rclpy reads 0 as "unset") is the plan start. Plan quantities
    (``Waypoints.t``, ``SlotBeamforming.slot_start_s/slot_end_s``, ``FlightStatus.t``)
    are seconds from plan start. Every stamp is mapped to mission time
    ``t = stamp - T0``. ``T0`` is measured from the bag when possible: a FlightStatus
    carries both its stamp and its plan time ``t``, so ``T0 = stamp - t``; otherwise the
    default is used and a warning says so.

Index base: users and targets are numbered from 0 everywhere (metrics, figures, CSV).

Rates (each has exactly one definition; paper's R_ave = (1/T) integral over [0, T] of the
weighted sum rate (11))
    ``planned_avg_rate``: R_ave of the plan: rate (11) at every planned waypoint with the
    beams of the slot in force, trapezoid-integrated over the waypoint grid, divided by T.
    This is the series drawn as "planned" in ``user_rates`` (its mean is this number).
    Without beams in the bag: the duration-weighted mean of the per-slot rates (method
    ``slot_mean``).
    ``planned_slot_design_rate_avg``: duration-weighted mean of each slot's rate at the
    single position its beams were designed for (an optimistic design value).
    ``planner_avg_rate``: the R_ave the planner reported last on /isac/planner/status
    (its own integration grid; the console's number).
    ``actual_avg_rate``: what the users received in flight, trapezoid-integrated over mission
    time and divided by T.  With the ground truth ``isac/world/users`` in the bag (issue 26: users
    that move) it is recomputed here: rate (11) at every odometry sample, with the beams in force
    of its slot, at the users' TRUE positions at that time (isac_common.slot_world.truth_at;
    absent users 0) -- :func:`true_rate_series`; without it (older bags, a static world) it is
    ``/isac/comm/rates`` as the sensing monitor measured it (at the scenario's users).
    ``actual_rate_positions`` says which; ``monitor_avg_rate`` is the monitor's number in both.

Sensing: margin of target j = 10 log10(Theta_r,j / Theta_j^th) [dB], eq. (12) vs (22a);
the worst margin at time t is min_j of it. Planned margins are the gains (12) along the
planned waypoints with the slot's planned beams; a violation is "in the plan" when the
plan itself is below threshold at that time, a "flight" violation when the plan holds and
the flight does not.

Every field of the metrics dictionary is declared in :data:`FIELDS` with its unit (or as
dimensionless / text / index); docs/METRICS.md lists them.
"""
from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from isac_common import topics
from isac_common.simtime import SIM_TIME_OFFSET_S
from isac_common.units import ratio_db, w_to_dbm

from .verdict import fields as verdict_fields

DEFAULT_T0_S = SIM_TIME_OFFSET_S   # sim time of plan start unless the bag says otherwise
FIG8_POINT = (500.0, 600.0)  # the paper's Fig. 8 target: the one nearest this point [m]
SCHEMA_VERSION = 2
ZERO_RATE = 1e-6  # bits/s/Hz: a user below this average rate is reported as a zero-rate user

# --------------------------------------------------------------------------- field catalogue
# dotted path -> (unit, meaning). Units: a physical unit, 'dB', 'dBm', '1' (dimensionless),
# 'count', 'index' (0-based), 'text', 'bool', 'path', 'sha256'. ``a[]`` is every element of
# list ``a``, ``a.*`` every key of mapping ``a``.
FIELDS: dict[str, tuple[str, str]] = {
    'schema_version': ('1', 'layout version of this file'),
    'index_base': ('1', 'first index of users and targets (0)'),
    'scheme': ('text', 'planning scheme (P0, P1, P2)'),
    'scenario': ('text', 'scenario name'),
    'horizon_s': ('s', 'mission horizon T'),
    'theta_th_w': ('W', 'gain threshold Theta_th of every target (a list if they differ)'),
    'theta_th_dbm': ('dBm', 'the same in dBm'),
    'gain_thresholds_w': ('W', 'per-target thresholds Theta_j^th'),
    'time_alignment.plan_start_sim_time_s': ('s', 'sim time of plan start T0'),
    'time_alignment.source': ('text', 'how T0 was found'),
    'time_alignment.note': ('text', 'mission time = header stamp - T0'),
    'planned_avg_rate': ('bits/s/Hz', 'R_ave of the plan along the planned waypoints (the planned rate)'),
    'planned_avg_rate_method': ('text', 'along_plan, or slot_mean without beams in the bag'),
    'planned_slot_design_rate_avg': ('bits/s/Hz', 'duration-weighted mean of the slots\' design-point rates'),
    'planner_avg_rate': ('bits/s/Hz', 'last R_ave reported by the planner (its own grid)'),
    'actual_avg_rate': ('bits/s/Hz', 'R_ave received in flight, at the true user positions when recorded '
                        '(see actual_rate_positions)'),
    'actual_rate_positions': ('text', 'where actual rates are taken: true (isac/world/users, recomputed) or '
                              'scenario (/isac/comm/rates)'),
    'monitor_avg_rate': ('bits/s/Hz', 'R_ave of /isac/comm/rates (the sensing monitor\'s own measurement)'),
    'actual_user_avg_rates': ('bits/s/Hz', 'per-user time-average rate in flight, user 0 first'),
    'planned_user_avg_rates': ('bits/s/Hz', 'per-user time-average rate along the plan, user 0 first'),
    'zero_rate_users': ('index', f'users whose actual average rate is below {ZERO_RATE:g} bits/s/Hz'),
    'targets[].index': ('index', 'target index'),
    'targets[].position': ('m', 'target position (x, y, z)'),
    'targets[].threshold_w': ('W', 'threshold of this target'),
    'targets[].min_gain_w': ('W', 'lowest received gain in flight'),
    'targets[].min_margin_db': ('dB', 'lowest margin in flight'),
    'targets[].min_margin_time_s': ('s', 'mission time of that lowest margin'),
    'targets[].time_below_threshold_s': ('s', 'time this target is below threshold in flight'),
    'targets[].planned_min_margin_db': ('dB', 'lowest margin along the plan'),
    'min_gain_margin_db': ('dB', 'lowest margin over all targets and the flight (= worst_target.margin_db)'),
    'worst_target.index': ('index', 'target with the lowest margin in flight'),
    'worst_target.time_s': ('s', 'mission time of that margin'),
    'worst_target.margin_db': ('dB', 'the lowest margin in flight'),
    'worst_target.position': ('m', 'its position'),
    'time_below_threshold_s': ('s', 'time at least one target is below threshold (union over targets)'),
    'time_below_threshold_target_sum_s': ('s', 'sum over targets of their times below threshold (>= the union)'),
    'violation_intervals[].start_s': ('s', 'start of a flight interval with a target below threshold'),
    'violation_intervals[].end_s': ('s', 'its end'),
    'violation_intervals[].targets': ('index', 'targets below threshold in it'),
    'violation_intervals[].min_margin_db': ('dB', 'lowest margin in it'),
    'violation_intervals[].in_plan': ('bool', 'the plan itself is below threshold somewhere in it'),
    'planned_min_margin_db': ('dB', 'lowest margin along the plan'),
    'planned_margin_method': ('text', 'along_plan, or slot_design without beams in the bag'),
    'planned_worst_target.index': ('index', 'target with the lowest planned margin'),
    'planned_worst_target.time_s': ('s', 'plan time of that margin'),
    'planned_worst_target.margin_db': ('dB', 'the lowest planned margin'),
    'planned_time_below_threshold_s': ('s', 'time the plan itself has a target below threshold'),
    'violation_split.in_plan_s': ('s', 'flight time below threshold where the plan is below too (plan violation)'),
    'violation_split.flight_only_s': ('s', 'flight time below threshold where the plan holds (flight violation)'),
    'fig8_point_m': ('m', 'the paper\'s Fig. 8 point (500, 600)'),
    'fig8_target': ('index', 'target nearest the Fig. 8 point (lowest index on a tie)'),
    'fig8_tied_targets': ('index', 'every target at that same distance'),
    'flight_state': ('text', 'last /uav/flight_status state'),
    'final_position_error_m': ('m', 'distance to the goal reported by the plant at completion'),
    'final_position_error_odometry_m': ('m', 'distance of the last odometry sample to the goal'),
    'saturation_time_s': ('s', 'flight time with at least one rotor clamped to [0, xi_max^2] (plant, 1 kHz)'),
    'rotor_saturation_time_s': ('s', 'the same per rotor 1..4'),
    'tracking_rms_error_m': ('m', 'RMS horizontal distance actual - planned'),
    'tracking_max_error_m': ('m', 'largest horizontal distance actual - planned'),
    'tracking_samples': ('count', 'odometry samples inside the plan\'s time span'),
    'max_speed_mps': ('m/s', 'largest horizontal speed in flight'),
    'v_max_mps': ('m/s', 'speed bound V_max of the scenario'),
    'replan.enabled': ('bool', 'the planner replanned (receding horizon; isac mission --online)'),
    'replan.adopted': ('count', 'replans published in time (PlannerStatus replan_outcome adopted)'),
    'replan.late': ('count', 'replans that missed their slot boundary: dropped, the plan in force stayed'),
    'replan.failed': ('count', 'replans without an acceptable window plan: dropped'),
    'replan.latency_median_s': ('s', 'median wall time of one replan (trigger to outcome), every outcome'),
    'replan.latency_p95_s': ('s', '95th percentile of that latency'),
    'replan.latency_max_s': ('s', 'largest replan latency'),
    'replan.plant_adopted': ('count', 'plan revisions the plant switched to at their slot boundary'),
    'replan.plant_refused': ('count', 'plan revisions the plant refused (arrived after their boundary)'),
    'rescue.triggered': ('count', 'rescue triggers: a saturating or diverging flight (PlannerStatus phase rescue)'),
    'rescue.adopted': ('count', 'rescue re-plans of the remainder published for their boundary'),
    'rescue.late': ('count', 'rescue re-plans that missed every boundary within two slots of their trigger'),
    'rescue.failed': ('count', 'rescue re-plans without an acceptable remainder plan (capped iterations) or with an error'),
    'rescue.infeasible': ('count', 'rescues whose goal p_F was unreachable in the time left (farther than V_max x time left)'),
    'rescue.infeasible_reasons': ('text', 'the planner\'s reason of each infeasible rescue'),
    'rescue.adoption_slots': ('count', 'per adopted rescue: its first slot minus the trigger\'s slot (1: the next '
                              'boundary; at most 2)'),
    'rescue.latency_max_s': ('s', 'largest wall time of a rescue, trigger to outcome'),
    'sensing_tasks.tasks': ('text', 'one record per sensing task the recorded task sets held (fields below; empty: '
                            'no task set in the bag)'),
    'sensing_tasks.refused': ('text', 'one record per refused add request (fields below; empty: none)'),
    'sensing_tasks.tasks[].task_id': ('index', 'sensing task id (0: the scenario\'s targets)'),
    'sensing_tasks.tasks[].description': ('text', 'how it was given (rectangle and grid, or points)'),
    'sensing_tasks.tasks[].num_points': ('count', 'its sensing points'),
    'sensing_tasks.tasks[].threshold_dbm': ('dBm', 'its threshold'),
    'sensing_tasks.tasks[].request_s': ('s', 'plan time it was requested (0 for task 0)'),
    'sensing_tasks.tasks[].window_s': ('s', 'its effective window [max(start, request + 2 slots), end], cut at '
                                       'its removal (then open at that end)'),
    'sensing_tasks.tasks[].removed_s': ('s', 'mission time the task set first lacked it (null: never removed)'),
    'sensing_tasks.tasks[].coverage': ('1', 'fraction of the odometry samples of its window (uniform in sim time) '
                                       'with the gain (12) >= threshold at every point, recomputed from the '
                                       'recorded beams in force and odometry'),
    'sensing_tasks.tasks[].samples': ('count', 'odometry samples in its window'),
    'sensing_tasks.tasks[].min_margin_db': ('dB', 'lowest margin over its points and window'),
    'sensing_tasks.tasks[].first_covered_slot': ('index', 'first slot from its request on whose window samples '
                                                 'are all covered (null: none)'),
    'sensing_tasks.tasks[].time_to_first_covered_s': ('s', 'from the request to the start of that slot\'s part of '
                                                      'the window'),
    'sensing_tasks.refused[].task_id': ('index', 'id of a refused add request'),
    'sensing_tasks.refused[].time_s': ('s', 'mission time of the refusal'),
    'sensing_tasks.refused[].reason': ('text', 'the planner\'s one-line reason'),
    'sensing_tasks.answer_time_max_s': ('s', 'largest wall time of an add-task answer (PlannerStatus elapsed_s)'),
    'remainder.requested': ('count', 'remainder re-plans requested: the user set changed (a user left or rejoined '
                                     'in the reports; PlannerStatus phase remainder)'),
    'remainder.adopted': ('count', 'requested remainder re-plans published for their boundary'),
    'remainder.late': ('count', 'requested remainder re-plans that missed every boundary within two slots of the '
                                'request'),
    'remainder.failed': ('count', 'requested remainder re-plans without an acceptable plan or with an error'),
    'remainder.infeasible': ('count', 'requested remainder re-plans whose goal p_F was unreachable in the time left'),
    'remainder.reasons': ('text', 'the reason of each request (who left, who rejoined)'),
    'remainder.latency_max_s': ('s', 'largest wall time of a requested remainder re-plan, request to outcome'),
    'planning_wall_time_s': ('s', 'planner wall time until the plan was published (PlannerStatus.elapsed_s)'),
    'flight_wall_time_s': ('s', 'wall time from first to last odometry sample (bag receive times)'),
    'wall_time_sources.*': ('text', 'where each wall time comes from'),
    'provenance.flown_commit': ('text', 'source commit of the code that flew (the bag\'s provenance record; null: none)'),
    'provenance.flown_dirty': ('bool', 'tracked files of the flying tree differed from that commit'),
    'provenance.analysed_commit': ('text', 'source commit of the analysing code (isac analyze)'),
    'provenance.analysed_dirty': ('bool', 'tracked files of the analysing tree differed from that commit'),
    'provenance.analysed_diff_sha256': ('sha256', 'digest of the analysing tree\'s uncommitted changes (git diff HEAD)'),
    'provenance.code_differs': ('bool', 'analysing code is not the code that flew (other commit, or other uncommitted '
                                'changes: diff digests differ; a warning says how); null: unknown'),
    'provenance.recorded.*': ('text', 'the bag\'s provenance record isac.provenance (isac_bringup.provenance)'),
    'provenance.scenario_sha256': ('sha256', 'digest of the recorded /isac/scenario message content'),
    'provenance.params_sha256': ('sha256', 'digest of the run\'s params.yaml (all node parameters)'),
    'provenance.params_file': ('path', 'that params.yaml'),
    'provenance.seed': ('1', 'seed of the plant disturbances'),
    'provenance.beam_mode': ('text', 'beams in force in flight: planned or online'),
    **verdict_fields(),   # `verdict.*`: the flight judged against its bounds (isac_bringup.verdict)
    'plan_feasible': ('bool', 'the flown plan passed the planner\'s acceptance test (false: planner phase failed, '
                      'flown with --fly-infeasible; null: no final planner status)'),
    'provenance.planner.phase': ('text', 'last planner phase (done, failed, ...)'),
    'provenance.planner.converged': ('bool', 'the planner reported convergence'),
    'provenance.planner.message': ('text', 'the planner\'s last status message (warnings included)'),
    'provenance.planner.outer_iterations': ('count', 'outer iterations of Algorithm 1'),
    'provenance.planner.max_constraint_violation': ('1', 'planner\'s worst scaled constraint violation'),
    'provenance.analysed_at_utc': ('text', 'ISO 8601 time of the analysis'),
    'message_counts.*': ('count', 'messages per recorded topic'),
    'bag': ('path', 'the analysed bag'),
    'figures': ('path', 'PNG figures (each with .pdf and .svg next to it)'),
    'data_files': ('path', 'CSV files of every plotted series'),
    'warnings': ('text', 'what the bag lacks or what to look at'),
    'units': ('text', 'this catalogue: field path -> unit'),
}


def units_map() -> dict[str, str]:
    """Field path -> unit, as written into metrics.json."""
    return {k: u for k, (u, _) in FIELDS.items()}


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


# --------------------------------------------------------------------------- maths
def slot_weighted_mean(start: np.ndarray, end: np.ndarray, values: np.ndarray) -> float:
    """Mean of per-slot ``values`` weighted by slot durations ``end - start``."""
    dur = np.asarray(end, float) - np.asarray(start, float)
    if dur.size == 0 or np.sum(dur) <= 0:
        raise ValueError('slots have no positive total duration')
    return float(np.sum(dur * np.asarray(values, float)) / np.sum(dur))


def trapezoid_average(t: np.ndarray, y: np.ndarray, horizon: float) -> float:
    """(1/horizon) * trapezoid integral of y(t) over the samples (sorted by t)."""
    order = np.argsort(t, kind='stable')
    t, y = np.asarray(t, float)[order], np.asarray(y, float)[order]
    if t.size < 2:
        raise ValueError('need at least two samples')
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / horizon)


def intervals_below(t: np.ndarray, g: np.ndarray, th: np.ndarray | float = 0.0) -> list[tuple[float, float]]:
    """Maximal intervals where g(t) < th(t), with g - th linear between samples (crossings
    located exactly on each sample interval)."""
    order = np.argsort(t, kind='stable')
    t = np.asarray(t, float)[order]
    d = (np.asarray(g, float) - np.broadcast_to(np.asarray(th, float), np.shape(g)))[order]
    out: list[tuple[float, float]] = []
    start = t[0] if len(t) and d[0] < 0 else None
    for i in range(len(t) - 1):
        a, b, dt = d[i], d[i + 1], t[i + 1] - t[i]
        if (a < 0) == (b < 0):
            continue
        cross = t[i] + dt * abs(a) / (abs(a) + abs(b)) if (abs(a) + abs(b)) > 0 else t[i]
        if a < 0:            # leaving the violation
            out.append((float(start), float(cross)))
            start = None
        else:                # entering it
            start = cross
    if start is not None:
        out.append((float(start), float(t[-1])))
    return out


def time_below(t: np.ndarray, g: np.ndarray, th: np.ndarray | float) -> float:
    """Total time g(t) < th(t) (see :func:`intervals_below`)."""
    if len(t) < 2:
        return 0.0
    return float(sum(b - a for a, b in intervals_below(t, g, th)))


def interpolate_plan(t_plan: np.ndarray, pos_plan: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Planned positions at times ``t`` (linear, per axis); NaN outside the plan."""
    out = np.full((len(t), pos_plan.shape[1]), np.nan)
    inside = (t >= t_plan[0] - 1e-9) & (t <= t_plan[-1] + 1e-9)
    for k in range(pos_plan.shape[1]):
        out[inside, k] = np.interp(t[inside], t_plan, pos_plan[:, k])
    return out


def _scenario_object(scn: dict[str, Any]) -> Any:
    """An isac_common Scenario of the recorded /isac/scenario (channel model inputs)."""
    from isac_common.scenario import load_scenario, scenario_from_dict
    base = load_scenario('paper').to_dict()
    base.update({k: scn[k] for k in ('altitude', 'num_antennas', 'p_max_w', 'beta0', 'noise_power_w',
                                     'path_loss_exponent', 'horizon_s', 'num_slots')})
    base.update({'name': scn['name'] or 'bag', 'users': scn['users'][:, :2].tolist(),
                 'user_weights': scn['user_weights'].tolist(), 'targets': scn['targets'][:, :2].tolist(),
                 'gain_thresholds_w': scn['gain_thresholds_w'].tolist()})
    base.pop('gain_threshold_dbm', None)
    return scenario_from_dict(base, source='bag')


def _has_beams(data: MissionData) -> bool:
    sch, scn = data.schedule, data.scenario
    return (sch is not None and 'w' in sch and len(sch['w']) > 0 and all(w.size for w in sch['w'])
            and data.waypoints is not None and len(data.waypoints['t']) > 1 and scn is not None
            and 'num_antennas' in scn)


def _slot_of(start: np.ndarray, t: np.ndarray) -> np.ndarray:
    return np.clip(np.searchsorted(start, t + 1e-9, side='right') - 1, 0, len(start) - 1)


def _step(start: np.ndarray, end: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A per-slot constant as samples (s0, v0), (e0, v0), (s1, v1), ...: its trapezoid
    integral is exactly sum (e - s) v."""
    t = np.ravel(np.c_[start, end])
    v = np.repeat(np.asarray(values, float), 2, axis=0)
    return t, v


def _along_plan(data: MissionData) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(scenario, waypoint times, waypoint positions (K, 2), the beams in force at each waypoint
    W (K, M, N), G_d (K, N, N)) for evaluating (11)/(12) along the plan."""
    sch = data.schedule
    s = _scenario_object(data.scenario)
    t = np.asarray(data.waypoints['t'], float)
    pos = np.asarray(data.waypoints['position'], float)[:, :2]
    slot = _slot_of(np.asarray(sch['start'], float), t)
    return s, t, pos, np.stack(sch['w'])[slot], np.stack(sch['gd'])[slot]


def planned_rate_series(data: MissionData) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, str] | None:
    """The plan's weighted sum rate (11) over plan time: (t, wsr, user rates (K, M) or None,
    method). ``planned_avg_rate`` is its trapezoid mean over T, the figure draws it."""
    sch = data.schedule
    if sch is None or not len(sch['wsr']):
        return None
    if _has_beams(data):
        from isac_beamformer import channel
        s, t, pos, W, G = _along_plan(data)
        ur = channel.user_rates(pos, W, G, s)
        wsr = channel.weighted_sum_rate(pos, W, G, s)
        return t - t[0], np.asarray(wsr, float), np.asarray(ur, float), 'along_plan'
    t, wsr = _step(sch['start'], sch['end'], sch['wsr'])
    ur = sch.get('user_rates')
    ur_s = _step(sch['start'], sch['end'], ur)[1] if ur is not None and ur.size else None
    return t, wsr, ur_s, 'slot_mean'


def true_rate_series(data: MissionData, t0: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Rates (11) received in flight at the users' TRUE positions (the bag's isac/world/users):
    at every odometry sample, the beams in force of its slot (isac/beamforming, else the plan's),
    the users where the truth puts them then.  (mission time t, weighted sum rate, user rates
    (K, M), present (K, M)); None without truth, odometry or beams."""
    wu, odo, scn = data.world_users, data.odometry, data.scenario
    if wu is None or odo is None or len(odo) == 0 or scn is None or 'num_antennas' not in scn:
        return None
    from isac_beamformer import channel
    from isac_common.slot_world import truth_at
    from .beam_map import beams_of_mission
    beams = beams_of_mission(data, data.beams_in_force)
    s = _scenario_object(scn)
    shape = (s.num_users, s.num_antennas)
    if wu['stamp'].shape[1] != s.num_users:
        return None
    t = mission_time(odo.stamp_s, t0)
    if data.schedule is not None and len(data.schedule['start']):   # the slots as the rest of the metrics cut them
        slot = _slot_of(np.asarray(data.schedule['start'], float), t)
    else:
        slot = np.clip(np.floor(t / s.slot_duration_s + 1e-9).astype(int), 0, s.num_slots - 1)
    keep = np.array([k in beams and np.shape(beams[k][0]) == shape for k in slot], bool)
    if not keep.any():
        return None
    t, slot, stamp = t[keep], slot[keep], odo.stamp_s[keep]
    W = np.stack([beams[k][0] for k in slot])
    G = np.stack([beams[k][1] for k in slot])
    users, present = truth_at(stamp, wu['stamp'], wu['present'], wu['positions'], wu['velocities'])
    ur = channel.user_rates_at(odo.values['position'][keep, :2], W, G, s, users, present)
    return t, ur @ s.user_weights, ur, present


def planned_gain_series(data: MissionData) -> tuple[np.ndarray, np.ndarray, str] | None:
    """Received gains (12) of the plan at every target over plan time: (t, gains (K, J) [W],
    method): along the planned waypoints with the slot's beams, or without beams in the
    bag each slot's design-point gains held over the slot."""
    sch = data.schedule
    if sch is None or not len(sch['start']):
        return None
    if _has_beams(data):
        from isac_beamformer import channel
        s, t, pos, W, G = _along_plan(data)
        return t - t[0], np.asarray(channel.beam_pattern_gains(pos, W, G, s), float), 'along_plan'
    tg = sch.get('target_gains')
    if tg is None or not tg.size or np.isnan(tg).all():
        return None
    t, g = _step(sch['start'], sch['end'], tg)
    return t, g, 'slot_design'


def actual_margins(data: MissionData, t0: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(mission time, margin [dB] of every target (L, J)) in flight."""
    g = data.gains
    if g is None or not len(g):
        return None
    return mission_time(g.stamp_s, t0), ratio_db(g.values['gains'], g.values['thresholds'])


def planned_margins(data: MissionData) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(plan time, planned margin [dB] of every target (K, J), method)."""
    pg = planned_gain_series(data)
    if pg is None or data.scenario is None:
        return None
    t, g, method = pg
    th = np.asarray(data.scenario['gain_thresholds_w'], float)
    if g.shape[1] != th.size:
        return None
    return t, ratio_db(g, th[None, :]), method


def violation_intervals(t: np.ndarray, margins: np.ndarray) -> list[dict[str, Any]]:
    """Intervals with the worst margin below 0 dB, the targets below in each and its lowest margin."""
    worst = margins.min(axis=1)
    out = []
    for a, b in intervals_below(t, worst, 0.0):
        inside = (t >= a - 1e-9) & (t <= b + 1e-9) & (worst < 0)
        if not inside.any():   # a crossing between two samples only
            inside = np.argmin(np.abs(t - 0.5 * (a + b))) == np.arange(len(t))
        below = np.where((margins[inside] < 0).any(axis=0))[0]
        out.append({'start_s': a, 'end_s': b, 'targets': [int(j) for j in below],
                    'min_margin_db': float(margins[inside].min())})
    return out


def to_dbm(w: float | np.ndarray) -> Any:
    return w_to_dbm(w)


def _f(x: Any) -> float | None:
    """JSON-friendly float: None for missing/NaN/inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def scenario_digest(scn: dict[str, Any] | None) -> str | None:
    """sha256 of the recorded scenario's content (arrays as lists, keys sorted)."""
    if scn is None:
        return None
    plain = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in scn.items()}
    return hashlib.sha256(json.dumps(plain, sort_keys=True).encode()).hexdigest()


def fig8_targets(targets: np.ndarray) -> tuple[int, list[int]]:
    """The target nearest :data:`FIG8_POINT` (lowest index on a tie) and every tied target."""
    d = np.hypot(targets[:, 0] - FIG8_POINT[0], targets[:, 1] - FIG8_POINT[1])
    tied = np.where(np.isclose(d, d.min(), rtol=0, atol=1e-6))[0]
    return int(tied[0]), [int(j) for j in tied]


# --------------------------------------------------------------------------- metrics
def compute(data: MissionData) -> dict[str, Any]:
    """All metrics of one run; missing inputs give None and a warning. Provenance that is
    not in the bag (commit, params) is added by :mod:`isac_bringup.analyze`."""
    warn = list(data.warnings)
    scn = data.scenario
    t0, t0_source = time_alignment(data)
    if not t0_source.startswith('FlightStatus'):
        warn.append('no FlightStatus with plan time: assumed plan start at sim time '
                    f'{DEFAULT_T0_S:g} s')
    m: dict[str, Any] = {
        'schema_version': SCHEMA_VERSION, 'index_base': 0,
        'scheme': None, 'scenario': scn['name'] if scn else None,
        'theta_th_w': None, 'theta_th_dbm': None, 'gain_thresholds_w': None, 'horizon_s': None,
        'time_alignment': {'plan_start_sim_time_s': t0, 'source': t0_source,
                           'note': 'mission time = header stamp (sim time) - plan_start_sim_time_s'},
    }
    # scheme: the plan's, else the schedule's, else the planner's
    for src in (data.waypoints, data.schedule):
        if src and src.get('scheme'):
            m['scheme'] = src['scheme']
            break
    else:
        schemes = [s['scheme'] for s in data.planner_status if s.get('scheme')]
        m['scheme'] = schemes[-1] if schemes else None
    if m['scheme'] is None:
        warn.append('scheme unknown (no /isac/plan/waypoints, /isac/plan/beamforming or planner status)')

    horizon = None
    if scn:
        th = np.asarray(scn['gain_thresholds_w'], float)
        m['gain_thresholds_w'] = th.tolist()
        if th.size:
            m['theta_th_w'] = _f(th[0]) if np.allclose(th, th[0]) else th.tolist()
            m['theta_th_dbm'] = _f(to_dbm(th[0])) if np.allclose(th, th[0]) else to_dbm(th).tolist()
        horizon = float(scn['horizon_s']) if scn['horizon_s'] > 0 else None
    else:
        warn.append('no /isac/scenario: thresholds, goal and horizon unknown')
    if horizon is None:
        horizon = next((s['horizon_s'] for s in reversed(data.flight_status) if s['horizon_s'] > 0), None)
    if horizon is None and data.waypoints is not None and len(data.waypoints['t']) > 1:
        horizon = float(data.waypoints['t'][-1] - data.waypoints['t'][0])
    m['horizon_s'] = horizon

    _rates(data, m, t0, horizon, warn)
    _sensing(data, m, t0, warn)
    _flight(data, m, t0, warn)
    _replan(data, m)
    _sensing_tasks(data, m, t0, warn)

    done = [s for s in data.planner_status if s.get('phase') == 'done']
    last = done[-1] if done else (data.planner_status[-1] if data.planner_status else None)
    m['planning_wall_time_s'] = _f(last['elapsed_s']) if last else None
    m['planner_avg_rate'] = _f(last['avg_rate']) if last else None
    if last is None:
        warn.append('no /isac/planner/status: planning wall time and planner status unknown')
    m['wall_time_sources'] = {
        'planning_wall_time_s': 'the planner\'s own clock (PlannerStatus.elapsed_s of its last status)',
        'flight_wall_time_s': 'bag receive times of the first and last /uav/odometry sample'}
    m['provenance'] = {
        'scenario_sha256': scenario_digest(scn),
        'planner': {'phase': last['phase'] if last else None,
                    'converged': bool(last.get('converged')) if last else None,
                    'message': last.get('message') if last else None,
                    'outer_iterations': int(last.get('outer_iteration', 0)) if last else None,
                    'max_constraint_violation': _f(last.get('max_constraint_violation')) if last else None},
    }
    # a plan published with phase 'failed' fails the planner's acceptance test (flown only on request)
    m['plan_feasible'] = {'done': True, 'failed': False}.get(last['phase']) if last else None
    if m['plan_feasible'] is False:
        warn.append('the flown plan fails the planner\'s acceptance test (planner phase failed)')
    if last is not None and any(w in (last.get('message') or '').lower() for w in ('warning', 'violat', ' only')):
        warn.append(f"planner: {last['message']}")
    m['message_counts'] = dict(sorted(data.counts.items()))
    m['warnings'] = warn
    return m


def _rates(data: MissionData, m: dict[str, Any], t0: float, horizon: float | None, warn: list[str]) -> None:
    m['planned_avg_rate'] = m['planned_slot_design_rate_avg'] = None
    m['planned_avg_rate_method'] = None
    m['planned_user_avg_rates'] = None
    sch = data.schedule
    if sch is not None and len(sch['wsr']):
        try:
            m['planned_slot_design_rate_avg'] = _f(slot_weighted_mean(sch['start'], sch['end'], sch['wsr']))
        except ValueError as exc:
            warn.append(f'planned slot rates: {exc}')
        if horizon:
            try:
                t, wsr, ur, method = planned_rate_series(data)
                m['planned_avg_rate'] = _f(trapezoid_average(t, wsr, horizon))
                m['planned_avg_rate_method'] = method
                if ur is not None and ur.ndim == 2:
                    m['planned_user_avg_rates'] = [_f(trapezoid_average(t, ur[:, k], horizon))
                                                   for k in range(ur.shape[1])]
            except (ValueError, KeyError) as exc:
                warn.append(f'planned average rate: {exc}')
    else:
        warn.append('no /isac/plan/beamforming: planned average rate unknown')
    m['actual_avg_rate'] = m['monitor_avg_rate'] = None
    m['actual_user_avg_rates'] = None
    m['zero_rate_users'] = None
    m['actual_rate_positions'] = None
    rates = data.rates
    if rates is not None and len(rates) >= 2 and horizon:
        m['monitor_avg_rate'] = _f(trapezoid_average(mission_time(rates.stamp_s, t0), rates.values['wsr'], horizon))
    true = true_rate_series(data, t0) if horizon else None
    if true is not None and len(true[0]) >= 2:
        tr, wsr, ur, _present = true
        m['actual_rate_positions'] = 'true'
    elif rates is not None and len(rates) >= 2 and horizon:
        tr, wsr, ur = mission_time(rates.stamp_s, t0), rates.values['wsr'], rates.values.get('user_rates')
        m['actual_rate_positions'] = 'scenario'
        if data.world_users is not None:
            warn.append('isac/world/users recorded but no odometry or beams to evaluate it: actual rates are '
                        '/isac/comm/rates')
    else:
        tr = None
    if tr is not None:
        m['actual_avg_rate'] = _f(trapezoid_average(tr, wsr, horizon))
        if ur is not None and ur.ndim == 2 and ur.shape[1]:
            m['actual_user_avg_rates'] = [_f(trapezoid_average(tr, ur[:, k], horizon))
                                          for k in range(ur.shape[1])]
            m['zero_rate_users'] = [k for k, r in enumerate(m['actual_user_avg_rates'])
                                    if r is not None and r < ZERO_RATE]
            if m['zero_rate_users']:
                warn.append(f"users {m['zero_rate_users']} (0-based) get zero rate for the whole flight")
        span = float(tr.max() - tr.min())
        if span < 0.95 * horizon:
            warn.append(f'{"odometry" if m["actual_rate_positions"] == "true" else "/" + topics.COMM_RATES} covers '
                        f'{span:.2f} s of the {horizon:.2f} s horizon: actual average rate counts the rest as zero')
    else:
        warn.append('fewer than two /isac/comm/rates samples (or no horizon): actual average rate unknown')


def _sensing(data: MissionData, m: dict[str, Any], t0: float, warn: list[str]) -> None:
    scn = data.scenario
    m.update({'targets': [], 'min_gain_margin_db': None, 'worst_target': None, 'time_below_threshold_s': None,
              'time_below_threshold_target_sum_s': None, 'violation_intervals': None,
              'planned_min_margin_db': None, 'planned_margin_method': None, 'planned_worst_target': None,
              'planned_time_below_threshold_s': None, 'violation_split': None,
              'fig8_point_m': list(FIG8_POINT), 'fig8_target': None, 'fig8_tied_targets': None})
    targets = np.asarray(scn['targets'], float) if scn else None
    if targets is not None and len(targets):
        m['fig8_target'], m['fig8_tied_targets'] = fig8_targets(targets)
    pm = planned_margins(data)
    if pm is not None:
        tp, mp, method = pm
        worst_p = mp.min(axis=1)
        k = int(np.argmin(worst_p))
        m['planned_min_margin_db'] = _f(worst_p[k])
        m['planned_margin_method'] = method
        m['planned_worst_target'] = {'index': int(np.argmin(mp[k])), 'time_s': float(tp[k]),
                                     'margin_db': _f(worst_p[k])}
        m['planned_time_below_threshold_s'] = time_below(tp, worst_p, 0.0)
    am = actual_margins(data, t0)
    if am is None:
        warn.append('no /isac/sensing/beam_pattern_gain: gain margins unknown')
        return
    tg, margins = am
    gains, ths = data.gains.values['gains'], data.gains.values['thresholds']
    for j in range(gains.shape[1]):
        i = int(np.argmin(margins[:, j]))
        m['targets'].append({
            'index': j,
            'position': targets[j].tolist() if targets is not None and j < len(targets) else None,
            'threshold_w': _f(ths[-1, j]),
            'min_gain_w': _f(gains[:, j].min()),
            'min_margin_db': _f(margins[i, j]),
            'min_margin_time_s': float(tg[i]),
            'time_below_threshold_s': time_below(tg, gains[:, j], ths[:, j]),
            'planned_min_margin_db': _f(pm[1][:, j].min()) if pm is not None and j < pm[1].shape[1] else None,
        })
    worst = margins.min(axis=1)
    i = int(np.argmin(worst))
    jw = int(np.argmin(margins[i]))
    m['min_gain_margin_db'] = _f(worst[i])
    m['worst_target'] = {'index': jw, 'time_s': float(tg[i]), 'margin_db': _f(worst[i]),
                         'position': targets[jw].tolist() if targets is not None and jw < len(targets) else None}
    m['time_below_threshold_s'] = time_below(tg, worst, 0.0)
    m['time_below_threshold_target_sum_s'] = float(sum(t['time_below_threshold_s'] for t in m['targets']))
    intervals = violation_intervals(tg, margins)
    if pm is not None:
        # the plan's worst margin at the flight's sample times (plan time = mission time)
        tp, mp, _ = pm
        plan_at = np.interp(tg, tp, mp.min(axis=1))
        for iv in intervals:
            inside = (tg >= iv['start_s'] - 1e-9) & (tg <= iv['end_s'] + 1e-9)
            iv['in_plan'] = bool((plan_at[inside] < 0).any())
        m['violation_split'] = {
            'in_plan_s': time_below(tg, np.maximum(worst, plan_at), 0.0),
            'flight_only_s': time_below(tg, np.maximum(worst, -plan_at), 0.0)}
    else:
        for iv in intervals:
            iv['in_plan'] = None
    m['violation_intervals'] = intervals
    if m['time_below_threshold_s'] > 0:
        warn.append(f"sensing threshold violated for {m['time_below_threshold_s']:.3f} s; worst target "
                    f"{jw} at t = {tg[i]:.2f} s: {worst[i]:+.2f} dB")


def _replan(data: MissionData, m: dict[str, Any]) -> None:
    """Receding-horizon replanning: outcomes and latencies from the planner's replan statuses,
    adoptions from the plant's last FlightStatus."""
    rep = [s for s in data.planner_status if s.get('replan_outcome')
           and s.get('phase') not in ('rescue', 'sensing_task', 'remainder')]
    lat = np.array([s['replan_latency_s'] for s in rep], float)
    last = data.flight_status[-1] if data.flight_status else {}
    adopted = last.get('adopted_revisions') or []
    m['replan'] = {
        'enabled': bool(rep),
        'adopted': sum(s['replan_outcome'] == 'adopted' for s in rep),
        'late': sum(s['replan_outcome'] == 'late' for s in rep),
        'failed': sum(s['replan_outcome'] == 'failed' for s in rep),
        'latency_median_s': _f(np.median(lat)) if lat.size else None,
        'latency_p95_s': _f(np.percentile(lat, 95)) if lat.size else None,
        'latency_max_s': _f(lat.max()) if lat.size else None,
        'plant_adopted': max(0, len(adopted) - 1) if adopted else 0,
        'plant_refused': int(last.get('revisions_refused', 0)),
    }
    res = [s for s in data.planner_status if s.get('phase') == 'rescue']
    out = [s for s in res if s['replan_outcome'] != 'triggered']
    m['rescue'] = {
        **{k: sum(s['replan_outcome'] == k for s in res)
           for k in ('triggered', 'adopted', 'late', 'failed', 'infeasible')},
        'infeasible_reasons': [s['message'] for s in out if s['replan_outcome'] == 'infeasible'],
        # the trigger's slot: PlannerStatus.outer_iteration of a rescue status
        'adoption_slots': [int(s.get('replan_first_slot', 0)) - int(s.get('outer_iteration', 0))
                           for s in out if s['replan_outcome'] == 'adopted'],
        'latency_max_s': _f(max(s['replan_latency_s'] for s in out)) if out else None,
    }
    req = [s for s in data.planner_status if s.get('phase') == 'remainder']
    out = [s for s in req if s['replan_outcome'] != 'requested']
    m['remainder'] = {
        **{k: sum(s['replan_outcome'] == k for s in req) for k in ('requested', 'adopted', 'late', 'failed', 'infeasible')},
        'reasons': [s['message'] for s in req if s['replan_outcome'] == 'requested'],
        'latency_max_s': _f(max(s['replan_latency_s'] for s in out)) if out else None,
    }


def _sensing_tasks(data: MissionData, m: dict[str, Any], t0: float, warn: list[str]) -> None:
    """Per-task coverage (issue 26 item 5) from the recorded task sets, beams in force and odometry;
    refusals from the planner's 'sensing_task' statuses."""
    dec = [s for s in data.planner_status if s.get('phase') == 'sensing_task']
    m['sensing_tasks'] = {
        'tasks': [],
        'refused': [{'task_id': int(s.get('outer_iteration', 0)), 'time_s': _f(s['stamp_s'] - t0) if 'stamp_s' in s else None,
                     'reason': s.get('message', '')} for s in dec if s.get('replan_outcome') == 'refused'],
        'answer_time_max_s': _f(max(s['elapsed_s'] for s in dec if s.get('replan_outcome') in ('accepted', 'refused')))
        if any(s.get('replan_outcome') in ('accepted', 'refused') for s in dec) else None}
    scn, odo = data.scenario, data.odometry
    if not data.sensing_tasks or scn is None or not scn.get('num_slots'):
        return
    from isac_beamformer import channel
    from isac_common.sensing_tasks import ADOPTION_DELAY_SLOTS
    base = _scenario_object(scn)
    dur = float(scn['horizon_s']) / int(scn['num_slots'])
    sets = sorted(data.sensing_tasks, key=lambda r: r['stamp_s'])
    seen: dict[int, dict[str, Any]] = {}
    for i, rec in enumerate(sets):
        ids = {k['task_id'] for k in rec['tasks']}
        for k in rec['tasks']:
            seen.setdefault(k['task_id'], dict(k, removed_s=None))
        for tid, k in seen.items():
            if tid not in ids and k['removed_s'] is None:
                k['removed_s'] = rec['stamp_s'] - t0
    t_odo = mission_time(odo.stamp_s, t0) if odo is not None and len(odo) else np.zeros(0)
    for tid, k in sorted(seen.items()):
        lo = k['start_s'] if tid == 0 else max(k['start_s'], k['request_s'] + ADOPTION_DELAY_SLOTS * dur)
        hi = k['end_s'] if k['removed_s'] is None else min(k['end_s'], k['removed_s'])
        entry = {'task_id': tid, 'description': k['description'], 'num_points': int(len(k['points'])),
                 'threshold_dbm': _f(to_dbm(k['threshold_w'])), 'request_s': _f(k['request_s']),
                 'window_s': [_f(lo), _f(hi)], 'removed_s': _f(k['removed_s']), 'coverage': None, 'samples': 0,
                 'min_margin_db': None, 'first_covered_slot': None, 'time_to_first_covered_s': None}
        m['sensing_tasks']['tasks'].append(entry)
        # a removal ends the requirement at its stamp: the slot then entered was solved without the task
        inside = (t_odo >= lo - 1e-9) & ((t_odo <= hi + 1e-9) if k['removed_s'] is None else (t_odo < hi - 1e-9))
        slots = np.clip(np.floor(t_odo / dur + 1e-9).astype(int), 0, int(scn['num_slots']) - 1)
        have = np.array([s in data.beams_in_force for s in slots], bool)
        if np.any(inside & ~have):
            warn.append(f'sensing task {tid}: {int(np.sum(inside & ~have))} samples without recorded beams in force')
        use = inside & have
        if tid == 0:
            th = np.asarray(scn['gain_thresholds_w'], float)
            pts = np.asarray(scn['targets'], float)[:, :2]
        else:
            th, pts = np.full(len(k['points']), k['threshold_w']), k['points']
        if not use.any() or not len(pts):
            continue
        pos = odo.values['position'][use, :2]
        W = np.stack([data.beams_in_force[s][0] for s in slots[use]])
        G = np.stack([data.beams_in_force[s][1] for s in slots[use]])
        gains = channel.beam_pattern_gains(pos, W, G, base.replace(targets=pts, gain_thresholds_w=th))
        ratio = (gains / th[None, :]).min(axis=1)
        ok = ratio >= 1.0
        entry.update(coverage=_f(ok.mean()), samples=int(use.sum()), min_margin_db=_f(ratio_db(ratio.min(), 1.0)))
        for s in range(int(np.floor(k['request_s'] / dur + 1e-9)), int(scn['num_slots'])):
            sel = slots[use] == s
            if sel.any() and ok[sel].all():
                entry['first_covered_slot'] = s
                entry['time_to_first_covered_s'] = _f(max(s * dur, lo) - k['request_s'])
                break
        if entry['coverage'] < 1.0:
            warn.append(f'sensing task {tid} covered {100 * entry["coverage"]:.1f} % of its window')


def _flight(data: MissionData, m: dict[str, Any], t0: float, warn: list[str]) -> None:
    scn = data.scenario
    done = [s for s in data.flight_status if s['state'] == 'complete']
    m['flight_state'] = data.flight_status[-1]['state'] if data.flight_status else None
    m['final_position_error_m'] = _f(done[-1]['final_position_error_m']) if done else None
    last = data.flight_status[-1] if data.flight_status else {}
    m['saturation_time_s'] = _f(last['saturation_time_s']) if 'saturation_time_s' in last else None
    m['rotor_saturation_time_s'] = ([_f(v) for v in last['rotor_saturation_time_s']]
                                    if last.get('rotor_saturation_time_s') else None)
    if not done:
        warn.append('no FlightStatus "complete": flight did not finish (or was not recorded)')
    m['final_position_error_odometry_m'] = None
    m['tracking_rms_error_m'] = m['tracking_max_error_m'] = m['tracking_samples'] = None
    m['max_speed_mps'] = None
    m['v_max_mps'] = _f(scn['v_max']) if scn else None
    m['flight_wall_time_s'] = None
    od = data.odometry
    if od is None or not len(od):
        warn.append('no /uav/odometry: tracking error, speed and flight wall time unknown')
        return
    pos = od.values['position']
    if scn:
        m['final_position_error_odometry_m'] = _f(np.hypot(*(pos[-1, :2] - np.asarray(scn['goal'][:2]))))
    vel = od.values.get('velocity')
    if vel is not None and np.any(vel[:, :2]):
        m['max_speed_mps'] = _f(np.hypot(vel[:, 0], vel[:, 1]).max())
    elif len(od) > 1:
        # no velocity in the odometry: finite differences of the positions
        to = mission_time(od.stamp_s, t0)
        dt = np.diff(to)
        ok = dt > 0
        sp = np.hypot(*np.diff(pos[:, :2], axis=0).T)[ok] / dt[ok]
        m['max_speed_mps'] = _f(sp.max()) if sp.size else None
    m['flight_wall_time_s'] = _f(od.recv_s.max() - od.recv_s.min())
    err = tracking_error(data, t0)
    if err is not None:
        e = err[1]
        m['tracking_rms_error_m'] = _f(np.sqrt(np.mean(e ** 2)))
        m['tracking_max_error_m'] = _f(e.max())
        m['tracking_samples'] = int(e.size)
    else:
        warn.append('no /isac/plan/waypoints overlapping the odometry: tracking error unknown')


def tracking_error(data: MissionData, t0: float) -> tuple[np.ndarray, np.ndarray] | None:
    """(mission time, horizontal distance from the plan) at every odometry sample inside
    the plan's time span; None without a plan or odometry."""
    wp, od = data.waypoints, data.odometry
    if wp is None or od is None or len(wp['t']) < 2 or not len(od):
        return None
    t = mission_time(od.stamp_s, t0)
    ref = interpolate_plan(np.asarray(wp['t'], float), np.asarray(wp['position'], float), t)
    ok = np.isfinite(ref[:, 0])
    if not np.any(ok):
        return None
    e = np.hypot(*(od.values['position'][ok, :2] - ref[ok, :2]).T)
    return t[ok], e
