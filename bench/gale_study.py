#!/usr/bin/env python3
"""Open loop vs receding-horizon replanning under a disturbance profile, many seeds (issue #14's
goal: the paper scenario, the ``gale`` profile, Theta_th = -25 dBm, seeds 0..9, P1 and P2).

Each flight is :func:`replan_closed_loop.fly` (the plant simulator, the planner's replan session
and the plant's adoption path, no ROS graph; replans at zero latency, none dropped) of one plan per
scheme, planned once with the online mission's options (``PlannerOptions(gain_margin=ONLINE_GAIN_MARGIN)``) and cached in
``--cache-dir``.  The replan settings are the mission's (``ReplanSettings()``: every slot, window
10 slots, 10 SQP iterations, 'tracking' prediction, disturbance 'auto': P1 estimates the wind, P2
plans with the nominal model).  The disturbance is the named profile of
``isac_bringup/config/disturbances.yaml`` (:func:`isac_bringup.disturbances.resolve`) with the
flight's seed.

Per flight: final error |p(T) - p_F|, tracking max / RMS (to the reference in force), and the
sensing and rate figures of the flown path as the sensing monitor computes them: at every
control sample (100 Hz) the true position with the beams in force (the planned slot beams of the
revision in force, :mod:`isac_beamformer.channel` (11) / (12)), the worst margin min_j
10 log10(Theta_r,j / Theta_j^th), the time it is below 0 dB (:func:`isac_analysis.metrics.time_below`)
as a fraction of T, and the actual R_ave (trapezoid mean of the weighted sum rate over T,
:func:`isac_analysis.metrics.trapezoid_average`).  The same figures along each plan itself are
the reference.  Writes ``--json`` and ``--figure`` (actual R_ave vs time below threshold, and the
final errors).  Usage (repo root)::

    nice -n 10 ./isac exec python bench/gale_study.py --schemes P1 P2 --seeds 0 1 2 3 4 5 6 7 8 9

Not a test.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import time

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _pkg in ('isac_analysis', 'isac_bringup'):
    _p = os.path.join(_ROOT, 'ros2_ws', 'src', _pkg)
    if _p not in sys.path:
        sys.path.insert(0, _p)
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import replan_closed_loop as rcl  # noqa: E402  (its own sys.path set-up comes first)
from isac_beamformer import channel  # noqa: E402
from isac_bringup.disturbances import resolve  # noqa: E402
from isac_analysis.metrics import time_below, trapezoid_average  # noqa: E402
from isac_common.scenario import load_scenario  # noqa: E402
from isac_common.simtime import slot_of  # noqa: E402
from isac_common.units import dbm_to_w, ratio_db  # noqa: E402
from isac_planner import PlannerOptions  # noqa: E402
from isac_planner.options import ONLINE_GAIN_MARGIN  # noqa: E402
from isac_planner.replan_session import ReplanSettings  # noqa: E402

MODES = ('open loop', 'replan')


def sensing_along(scn, t: np.ndarray, pos: np.ndarray, beams_at: list) -> dict:
    """Worst margin, time below threshold and R_ave of positions ``pos`` (n, 2) at plan times ``t``
    with ``beams_at[i]`` = (w, gd) the beams in force at sample i (as the sensing monitor does)."""
    W = np.stack([b[0] for b in beams_at])
    G = np.stack([b[1] for b in beams_at])
    gains = channel.beam_pattern_gains(pos, W, G, scn)
    margins = ratio_db(gains, scn.gain_thresholds_w[None, :])
    worst = margins.min(axis=1)
    wsr = channel.weighted_sum_rate(pos, W, G, scn)
    T = scn.horizon_s
    below = time_below(t, worst, 0.0)
    return dict(time_below_s=below, time_below_frac=below / T, min_margin_db=float(worst.min()),
                min_margin_time_s=float(t[int(np.argmin(worst))]), avg_rate=trapezoid_average(t, wsr, T))


def flown_sensing(scn, tr: dict) -> dict:
    """:func:`sensing_along` of a flight trace (:func:`replan_closed_loop.fly` ``trace``): the beams of
    sample i are the slot beams of the revision in force then (beams of the slot of its plan time)."""
    P, Ts = scn.num_slots, scn.slot_duration_s
    beams_at = []
    for t, rev in zip(tr['t'], tr['revision']):
        rec = tr['records'][int(rev)]
        s = slot_of(float(t), Ts, P)
        b = rec.beams[s - int(getattr(rec, 'first_slot', 0))]
        beams_at.append((np.asarray(b.w), np.asarray(b.gd)))
    return sensing_along(scn, tr['t'], tr['pos'], beams_at)


def planned_sensing(scn, res) -> dict:
    """:func:`sensing_along` of the plan's own trajectory (its RK4 grid) with its slot beams."""
    t, pos = np.asarray(res.trajectory.t, float), np.asarray(res.trajectory.position, float)[:, :2]
    beams_at = [(np.asarray(res.beams[slot_of(float(ti), scn.slot_duration_s, scn.num_slots)].w),
                 np.asarray(res.beams[slot_of(float(ti), scn.slot_duration_s, scn.num_slots)].gd)) for ti in t]
    return sensing_along(scn, t - t[0], pos, beams_at)


def summary(rows: list, keys: tuple) -> dict:
    out = {}
    for k in keys:
        v = np.array([r[k] for r in rows], float)
        out[k] = dict(mean=float(v.mean()), max=float(v.max()), min=float(v.min()), median=float(np.median(v)))
    return out


KEYS = ('final_error_m', 'tracking_max_m', 'tracking_rms_m', 'time_below_frac', 'min_margin_db', 'avg_rate')


def figure(path: str, doc: dict) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    schemes = [s for s in doc['schemes'] if any(r['scheme'] == s for r in doc['rows'])]
    fig, axes = plt.subplots(1, len(schemes) + 1, figsize=(5.2 * (len(schemes) + 1), 4.4))
    style = {'open loop': dict(marker='o', color='tab:red'), 'replan': dict(marker='s', color='tab:blue')}
    for ax, sch in zip(axes, schemes):
        for mode in MODES:
            rs = [r for r in doc['rows'] if r['scheme'] == sch and r['mode'] == mode and not r['diverged']]
            ax.scatter([100 * r['time_below_frac'] for r in rs], [r['avg_rate'] for r in rs], label=mode,
                       alpha=0.8, **style[mode])
        pl = doc['plans'][sch]
        ax.scatter([100 * pl['sensing']['time_below_frac']], [pl['sensing']['avg_rate']], marker='*', s=160,
                   color='k', label='plan (no disturbance)')
        ax.axvline(1.0, color='grey', ls='--', lw=0.8)
        ax.set_xlabel('time below $\\Theta^{th}$ [% of T]')
        ax.set_ylabel('actual $R_{ave}$ [bit/s/Hz]')
        ax.set_title(f"{sch}, {doc['profile']}, $\\Theta^{{th}}$ = {doc['theta_dbm']:g} dBm")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax = axes[-1]
    data, labels = [], []
    for sch in schemes:
        for mode in MODES:
            rs = [r for r in doc['rows'] if r['scheme'] == sch and r['mode'] == mode and not r['diverged']]
            if rs:
                data.append([r['final_error_m'] for r in rs])
                labels.append(f'{sch}\n{mode}')
    ax.boxplot(data, tick_labels=labels)
    ax.axhline(1.0, color='grey', ls='--', lw=0.8)
    ax.set_yscale('log')
    ax.set_ylabel('final error |p(T) - p_F| [m]')
    ax.set_title(f"final error over {len(doc['seeds'])} seeds")
    ax.grid(alpha=0.3, which='both')
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='paper')
    ap.add_argument('--theta-dbm', type=float, default=-25.0)
    ap.add_argument('--profile', default='gale', help='disturbance profile name (disturbances.yaml) or file')
    ap.add_argument('--schemes', nargs='+', default=['P1', 'P2'])
    ap.add_argument('--seeds', type=int, nargs='+', default=list(range(10)))
    ap.add_argument('--cache-dir', default='/tmp/gale')
    ap.add_argument('--json', default='/tmp/gale/gale_study.json')
    ap.add_argument('--figure', default='/tmp/gale/gale_study.png')
    ap.add_argument('--set', nargs='*', default=[], metavar='KEY=VALUE',
                    help='diagnosis: override a scalar of the profile (e.g. motor_tau_s=0)')
    ap.add_argument('--gain-margin', type=float, default=ONLINE_GAIN_MARGIN,
                    help='PlannerOptions.gain_margin (relative: Theta_r >= (1 + m) Theta^th) of the plan and '
                         'of the replan windows; default the online mission\'s (isac mission --online: '
                         f'{ONLINE_GAIN_MARGIN:g}). Its own cache file')
    ap.add_argument('--from-json', nargs='*', default=[],
                    help='only summarise and draw these (possibly partial) JSONs of this script, merged')
    a = ap.parse_args()
    if a.from_json:
        docs = []
        for path in a.from_json:
            with open(path) as fh:
                docs.append(json.load(fh))
        doc = docs[0]
        for d in docs[1:]:
            doc['schemes'] += [s for s in d['schemes'] if s not in doc['schemes']]
            doc['plans'].update(d['plans'])
            doc['rows'] += d['rows']
            doc['loadavg'] += d['loadavg']
            doc['commit'] = '+'.join(sorted({*doc['commit'].split('+'), d['commit']}))
        finish(doc, a.json, a.figure)
        return
    scn = load_scenario(a.scenario).with_threshold(dbm_to_w(a.theta_dbm))
    profile = resolve(a.profile)
    if a.set:
        over = {k: float(v) for k, v in (kv.split('=', 1) for kv in a.set)}
        profile = dataclasses.replace(profile, name=profile.name + ''.join(f' {k}={v:g}' for k, v in over.items()),
                                      values={**profile.values, **over})
        profile.model(0)    # the model's own validation of the overrides
    settings = ReplanSettings()
    opts = PlannerOptions(gain_margin=a.gain_margin)
    tag = '' if a.gain_margin == PlannerOptions().gain_margin else f'_gm{a.gain_margin:g}'
    os.makedirs(a.cache_dir, exist_ok=True)
    commit = subprocess.run(['git', '-C', _ROOT, 'rev-parse', '--short', 'HEAD'], capture_output=True,
                            text=True).stdout.strip()
    doc = dict(scenario=a.scenario, theta_dbm=a.theta_dbm, profile=profile.to_dict()['name'],
               profile_values=profile.to_dict(), schemes=a.schemes, seeds=a.seeds, commit=commit,
               settings=dataclasses.asdict(settings), gain_margin=opts.gain_margin, plans={}, rows=[],
               loadavg=[])
    for sch in a.schemes:
        res = rcl.get_plan(scn, sch, os.path.join(a.cache_dir, f'{a.scenario}_{a.theta_dbm:g}dBm_{sch}{tag}.pkl'), opts)
        ps = planned_sensing(scn, res)
        doc['plans'][sch] = dict(success=bool(res.success), planner_avg_rate=float(res.avg_rate), sensing=ps,
                                 min_gain_margin_db=float(res.constraints.min_gain_margin_db))
        print(f'{sch} plan: success {res.success}, planner R_ave {res.avg_rate:.4f}; along its grid R_ave '
              f"{ps['avg_rate']:.4f}, below {100 * ps['time_below_frac']:.3f} %, min margin "
              f"{ps['min_margin_db']:+.4f} dB", flush=True)
        for seed in a.seeds:
            dist = profile.model(seed)
            for mode in MODES:
                t0 = time.monotonic()
                r = rcl.fly(scn, res, dist, None if mode == 'open loop' else settings, late_attempt=0, options=opts,
                            trace=True)
                tr = r.pop('trace', None)
                if not r['diverged']:
                    r.update(flown_sensing(scn, tr))
                r.pop('slot_rms_m', None)
                r.update(scheme=sch, seed=seed, mode=mode, wall_s=time.monotonic() - t0, loadavg=os.getloadavg())
                r['outcome_counts'] = {o: sum(1 for _, x in r['outcomes'] if x == o)
                                       for o in ('adopted', 'late', 'failed')}
                # of the failed: windows solved but refused as a revision (receding.remainder_violation)
                r['outcome_counts']['refused'] = sum(1 for m in r.get('outcome_messages', [])
                                                     if 'revision refused' in m)
                doc['rows'].append(r)
                doc['loadavg'].append(os.getloadavg())
                if r['diverged']:
                    print(f'{sch} seed {seed} {mode}: DIVERGED', flush=True)
                else:
                    print(f"{sch} seed {seed} {mode:9s}: final {r['final_error_m']:.3f} m, tracking max "
                          f"{r['tracking_max_m']:.3f} RMS {r['tracking_rms_m']:.3f} m, below "
                          f"{100 * r['time_below_frac']:.2f} %, min margin {r['min_margin_db']:+.2f} dB, R_ave "
                          f"{r['avg_rate']:.4f}, replans {r['outcome_counts']}, {r['wall_s']:.0f} s, load "
                          f"{os.getloadavg()[0]:.1f}", flush=True)
                with open(a.json, 'w') as fh:    # after every flight: a partial run keeps its rows
                    json.dump(doc, fh, indent=1, default=float)
    finish(doc, a.json, a.figure)


def finish(doc: dict, json_path: str, figure_path: str) -> None:
    """The summary (mean / median / max over seeds per scheme and mode) into ``doc``, printed,
    written to ``json_path``; the figure to ``figure_path``."""
    doc['summary'] = {}
    for sch in doc['schemes']:
        for mode in MODES:
            rs = [r for r in doc['rows'] if r['scheme'] == sch and r['mode'] == mode and not r['diverged']]
            if rs:
                s = summary(rs, KEYS)
                s['n'] = len(rs)
                s['diverged'] = sum(1 for r in doc['rows']
                                    if r['scheme'] == sch and r['mode'] == mode and r['diverged'])
                doc['summary'][f'{sch} {mode}'] = s
                print(f'{sch} {mode:9s} ({len(rs)} seeds) mean / max: ' + ', '.join(
                    f"{k} {s[k]['mean']:.4g} / {s[k]['max']:.4g}" for k in KEYS), flush=True)
    la = np.array(doc['loadavg'])
    print(f'load average over the run (1 min): mean {la[:, 0].mean():.2f}, max {la[:, 0].max():.2f}')
    print('| scheme | mode | seeds | final error [m] | tracking max [m] | tracking RMS [m] | time below [% of T] '
          '| min margin [dB] | actual R_ave | replans adopted / failed (of which refused) | seeds meeting both goals |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for key, s in doc['summary'].items():
        sch, mode = key.split(' ', 1)
        rs = [r for r in doc['rows'] if r['scheme'] == sch and r['mode'] == mode]
        ad = sum(r['outcome_counts']['adopted'] for r in rs)
        fa = sum(r['outcome_counts']['failed'] for r in rs)
        rf = sum(r['outcome_counts'].get('refused', 0) for r in rs)
        ok = sum(1 for r in rs if not r['diverged'] and r['time_below_frac'] <= 0.01 and r['final_error_m'] <= 1.0)
        cell = lambda k, f=1.0, fmt='.3g': f"{f * s[k]['mean']:{fmt}} / {f * s[k]['max']:{fmt}}"  # noqa: E731
        print(f"| {sch} | {mode} | {s['n']} | {cell('final_error_m')} | {cell('tracking_max_m')} | "
              f"{cell('tracking_rms_m')} | {cell('time_below_frac', 100.0)} | "
              f"{s['min_margin_db']['mean']:+.2f} / {s['min_margin_db']['min']:+.2f} (min) | "
              f"{s['avg_rate']['mean']:.2f} / {s['avg_rate']['min']:.2f} (min) | "
              + (f'{ad} / {fa} ({rf}) |' if mode == 'replan' else '- |') + f' {ok} / {len(rs)} |')
    with open(json_path, 'w') as fh:
        json.dump(doc, fh, indent=1, default=float)
    if figure_path:
        figure(figure_path, doc)


if __name__ == '__main__':
    main()
