"""Time series of a mission derived from its data: planned and true rates, planned and actual
sensing margins (12), violation intervals, the tracking error, the Fig. 8 target."""
from __future__ import annotations

from typing import Any

import numpy as np

from isac_common.units import ratio_db

from .data import MissionData, mission_time
from .maths import interpolate_plan, intervals_below


FIG8_POINT = (500.0, 600.0)  # the paper's Fig. 8 target: the one nearest this point [m]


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
    from ..beam_map import beams_of_mission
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


def fig8_targets(targets: np.ndarray) -> tuple[int, list[int]]:
    """The target nearest :data:`FIG8_POINT` (lowest index on a tie) and every tied target."""
    d = np.hypot(targets[:, 0] - FIG8_POINT[0], targets[:, 1] - FIG8_POINT[1])
    tied = np.where(np.isclose(d, d.min(), rtol=0, atol=1e-6))[0]
    return int(tied[0]), [int(j) for j in tied]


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
