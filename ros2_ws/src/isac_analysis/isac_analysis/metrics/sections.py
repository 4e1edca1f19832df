""":func:`compute`: the metrics dictionary of one run, section by section (rates, sensing, flight,
replanning, sensing tasks)."""
from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np

from isac_common import topics
from isac_common.units import ratio_db

from .data import DEFAULT_T0_S, MissionData, mission_time, time_alignment
from .fields import SCHEMA_VERSION, ZERO_RATE
from .maths import _f, slot_weighted_mean, time_below, to_dbm, trapezoid_average
from .series import (FIG8_POINT, _scenario_object, actual_margins, fig8_targets, planned_margins,
                     planned_rate_series, tracking_error, true_rate_series, violation_intervals)


def scenario_digest(scn: dict[str, Any] | None) -> str | None:
    """sha256 of the recorded scenario's content (arrays as lists, keys sorted)."""
    if scn is None:
        return None
    plain = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in scn.items()}
    return hashlib.sha256(json.dumps(plain, sort_keys=True).encode()).hexdigest()


def compute(data: MissionData) -> dict[str, Any]:
    """All metrics of one run; missing inputs give None and a warning. Provenance that is
    not in the bag (commit, params) is added by :mod:`isac_analysis.analyze`."""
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
