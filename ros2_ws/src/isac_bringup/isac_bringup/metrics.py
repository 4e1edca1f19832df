"""Mission metrics from the arrays of a recorded mission (no ROS, no bag I/O).

Time convention (one place: :func:`time_alignment`)
    Header stamps of the mission nodes are **sim time**, and sim time ``T0`` (1.0 s by
    default: rclpy reads 0 as "unset") is the plan start. Plan quantities
    (``Waypoints.t``, ``SlotBeamforming.slot_start_s/slot_end_s``, ``FlightStatus.t``)
    are seconds from plan start. Every stamp is mapped to mission time
    ``t = stamp - T0``. ``T0`` is measured from the bag when possible: a FlightStatus
    carries both its stamp and its plan time ``t``, so ``T0 = stamp - t``; otherwise the
    default is used and a warning says so.

Averages (paper's R_ave = (1/T) integral of the weighted sum rate over [0, T])
    planned: the weighted sum rate (11) along the planned waypoints with each slot's
    planned beams held over its slot, trapezoid-integrated over the plan's time grid and
    divided by T (what the planner maximises); ``planned_slot_rate_avg`` is the cruder
    time-weighted mean of the per-slot rates at the positions the beams were designed for.
    actual: trapezoid integral of ``/isac/comm/rates`` over mission time, divided by T.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from isac_common.units import ratio_db, w_to_dbm

from isac_common.simtime import SIM_TIME_OFFSET_S

DEFAULT_T0_S = SIM_TIME_OFFSET_S   # sim time of plan start unless the bag says otherwise
FIG8_POINT = (500.0, 600.0)  # the paper's Fig. 8 target: the one nearest this point


@dataclass
class Series:
    """Samples of one topic: sim-time header stamps [s], bag receive times [s], values."""

    stamp_s: np.ndarray
    recv_s: np.ndarray
    values: dict[str, np.ndarray] = field(default_factory=dict)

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
    counts: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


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


def time_below(t: np.ndarray, g: np.ndarray, th: np.ndarray | float) -> float:
    """Total time g(t) < th(t), with g - th linear between samples (crossings located
    exactly on each interval)."""
    order = np.argsort(t, kind='stable')
    t = np.asarray(t, float)[order]
    d = (np.asarray(g, float) - np.broadcast_to(np.asarray(th, float), np.shape(g)))[order]
    total = 0.0
    for i in range(len(t) - 1):
        a, b, dt = d[i], d[i + 1], t[i + 1] - t[i]
        if a < 0 and b < 0:
            total += dt
        elif a < 0 <= b or b < 0 <= a:
            below = a if a < 0 else b
            total += dt * (-below) / (abs(a) + abs(b)) if (abs(a) + abs(b)) > 0 else 0.0
    return float(total)


def interpolate_plan(t_plan: np.ndarray, pos_plan: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Planned positions at times ``t`` (linear, per axis); NaN outside the plan."""
    out = np.full((len(t), pos_plan.shape[1]), np.nan)
    inside = (t >= t_plan[0] - 1e-9) & (t <= t_plan[-1] + 1e-9)
    for k in range(pos_plan.shape[1]):
        out[inside, k] = np.interp(t[inside], t_plan, pos_plan[:, k])
    return out


def planned_rate_along_plan(scn: dict[str, Any], waypoints: dict[str, Any], sch: dict[str, Any],
                            horizon: float) -> float:
    """R_ave of the plan: rate (11) at every waypoint with the beams of the slot in force."""
    from isac_beamformer import channel
    from isac_common.scenario import load_scenario
    base = load_scenario('paper').to_dict()
    base.update({k: scn[k] for k in ('altitude', 'num_antennas', 'p_max_w', 'beta0', 'noise_power_w',
                                     'path_loss_exponent', 'horizon_s', 'num_slots')})
    base.update({'name': scn['name'] or 'bag', 'users': scn['users'][:, :2].tolist(),
                 'user_weights': scn['user_weights'].tolist(), 'targets': scn['targets'][:, :2].tolist(),
                 'gain_thresholds_w': scn['gain_thresholds_w'].tolist()})
    base.pop('gain_threshold_dbm', None)
    from isac_common.scenario import scenario_from_dict
    s = scenario_from_dict(base, source='bag')
    t = np.asarray(waypoints['t'], float)
    pos = np.asarray(waypoints['position'], float)[:, :2]
    start = np.asarray(sch['start'], float)
    slot = np.clip(np.searchsorted(start, t + 1e-9, side='right') - 1, 0, len(start) - 1)
    W = np.stack(sch['w'])[slot]
    G = np.stack(sch['gd'])[slot]
    wsr = channel.weighted_sum_rate(pos, W, G, s)
    return trapezoid_average(t - t[0], wsr, horizon)


def to_dbm(w: float | np.ndarray) -> Any:
    return w_to_dbm(w)


def _f(x: Any) -> float | None:
    """JSON-friendly float: None for missing/NaN/inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


# --------------------------------------------------------------------------- metrics
def compute(data: MissionData) -> dict[str, Any]:
    """All metrics of one run; missing inputs give None and a warning."""
    warn = list(data.warnings)
    scn = data.scenario
    t0, t0_source = time_alignment(data)
    if not t0_source.startswith('FlightStatus'):
        warn.append('no FlightStatus with plan time: assumed plan start at sim time '
                    f'{DEFAULT_T0_S:g} s')
    m: dict[str, Any] = {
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

    # ---- rates
    m['planned_avg_rate'] = None
    sch = data.schedule
    if sch is not None and len(sch['wsr']):
        try:
            m['planned_avg_rate'] = _f(slot_weighted_mean(sch['start'], sch['end'], sch['wsr']))
        except ValueError as exc:
            warn.append(f'planned average rate: {exc}')
    else:
        warn.append('no /isac/plan/beamforming: planned average rate unknown')
    m['planned_slot_rate_avg'] = m['planned_avg_rate']
    m['planned_avg_rate_method'] = 'slot_mean'
    has_beams = sch is not None and 'w' in sch and all(w.size for w in sch['w'])
    if has_beams and data.waypoints is not None and scn is not None and 'num_antennas' in scn and horizon:
        try:
            m['planned_avg_rate'] = _f(planned_rate_along_plan(scn, data.waypoints, sch, horizon))
            m['planned_avg_rate_method'] = 'along_plan'
        except (ValueError, KeyError) as exc:
            warn.append(f'planned average rate along the plan: {exc}; using the per-slot mean')
    m['actual_avg_rate'] = None
    m['actual_user_avg_rates'] = None
    rates = data.rates
    if rates is not None and len(rates) >= 2 and horizon:
        tr = mission_time(rates.stamp_s, t0)
        m['actual_avg_rate'] = _f(trapezoid_average(tr, rates.values['wsr'], horizon))
        ur = rates.values.get('user_rates')
        if ur is not None and ur.ndim == 2 and ur.shape[1]:
            m['actual_user_avg_rates'] = [_f(trapezoid_average(tr, ur[:, k], horizon))
                                          for k in range(ur.shape[1])]
        span = float(tr.max() - tr.min())
        if span < 0.95 * horizon:
            warn.append(f'/isac/comm/rates covers {span:.2f} s of the {horizon:.2f} s horizon: '
                        'actual average rate counts the rest as zero')
    else:
        warn.append('fewer than two /isac/comm/rates samples (or no horizon): actual average rate unknown')

    # ---- sensing
    m['targets'] = []
    m['min_gain_margin_db'] = None
    m['time_below_threshold_s'] = None
    m['fig8_target'] = None
    g = data.gains
    if g is not None and len(g) >= 1:
        tg = mission_time(g.stamp_s, t0)
        gains, ths = g.values['gains'], g.values['thresholds']
        targets = np.asarray(scn['targets'], float) if scn else None
        for j in range(gains.shape[1]):
            margin = ratio_db(gains[:, j], ths[:, j])
            m['targets'].append({
                'index': j,
                'position': targets[j].tolist() if targets is not None and j < len(targets) else None,
                'threshold_w': _f(ths[-1, j]),
                'min_gain_w': _f(gains[:, j].min()),
                'min_margin_db': _f(margin.min()),
                'time_below_threshold_s': time_below(tg, gains[:, j], ths[:, j]) if len(g) > 1 else 0.0,
            })
        margins = ratio_db(gains, ths).min(axis=1)
        m['min_gain_margin_db'] = _f(margins.min())
        # time when at least one target is below its threshold
        m['time_below_threshold_s'] = time_below(tg, margins, 0.0) if len(g) > 1 else 0.0
        if targets is not None and len(targets):
            m['fig8_target'] = int(np.argmin(np.hypot(targets[:, 0] - FIG8_POINT[0],
                                                       targets[:, 1] - FIG8_POINT[1])))
    else:
        warn.append('no /isac/sensing/beam_pattern_gain: gain margins unknown')

    # ---- flight
    done = [s for s in data.flight_status if s['state'] == 'complete']
    m['flight_state'] = data.flight_status[-1]['state'] if data.flight_status else None
    m['final_position_error_m'] = _f(done[-1]['final_position_error_m']) if done else None
    if not done:
        warn.append('no FlightStatus "complete": flight did not finish (or was not recorded)')
    m['final_position_error_odometry_m'] = None
    m['tracking_rms_error_m'] = m['tracking_max_error_m'] = None
    m['max_speed_mps'] = None
    m['v_max_mps'] = _f(scn['v_max']) if scn else None
    m['flight_wall_time_s'] = None
    od = data.odometry
    if od is not None and len(od):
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
    else:
        warn.append('no /uav/odometry: tracking error, speed and flight wall time unknown')

    elapsed = [s['elapsed_s'] for s in data.planner_status]
    m['planning_wall_time_s'] = _f(elapsed[-1]) if elapsed else None
    if not elapsed:
        warn.append('no /isac/planner/status: planning wall time unknown')
    m['message_counts'] = dict(sorted(data.counts.items()))
    m['warnings'] = warn
    return m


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
