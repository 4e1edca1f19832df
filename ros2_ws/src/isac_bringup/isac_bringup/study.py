"""`isac study`: Monte-Carlo over the plant's disturbance seeds for chosen schemes and beam
modes, each cell a whole `isac mission` run as a Dask task (embedded LocalCluster by default,
any cluster with --scheduler).

Cells: scheme x beam mode x disturbance profile x seed; one profile and one seed fix the
wind, gusts, odometry noise and motor lag of a flight (config/disturbances.yaml), so every
cell is reproducible. Per cell: the flown (actual) R_ave, the time any target is below its
threshold, the minimum gain margin, the final and the maximum tracking error. Writes
OUT/study.csv (one row per cell), OUT/study.json (cells + per-group summary),
OUT/study_box.png (box plots per scheme and beam mode) and OUT/study_scatter.png (rate vs
time below threshold). A cell whose flight missed a bound of its verdict (isac_bringup.verdict)
is counted apart (`violations` per group, column `verdict`) and marked in both figures.
Finished cells are reused, failed ones retried once, then reported.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Optional

import numpy as np

from isac_bringup.cells import CellConfig
from isac_common.cliargs import ArgumentParser, checked
from isac_planner import schemes
from isac_bringup.cluster import (CellRunner, InputError, add_cluster_args, client_commit, load_inputs,
                                  report_written, write_csv)
from isac_bringup.sweep import check_mission_inputs, resolve_disturbance

METRICS = ('planned_avg_rate', 'actual_avg_rate', 'time_below_threshold_s', 'min_gain_margin_db',
           'final_position_error_m', 'tracking_max_error_m', 'tracking_rms_error_m')
FIELDS = ['scheme', 'beam_mode', 'disturbance', 'seed', 'theta_th_dbm', 'status', 'verdict', *METRICS, 'wall_s',
          'attempts', 'worker', 'dir', 'key', 'message']
# what the figures show: (metric, axis label)
PANELS = (('actual_avg_rate', 'actual R_ave [bits/s/Hz]'), ('time_below_threshold_s', 'time below threshold [s]'),
          ('final_position_error_m', 'final position error [m]'), ('tracking_max_error_m', 'max tracking error [m]'))


def cell_name(scheme: str, beam_mode: str, profile: str, seed: int) -> str:
    return f'{scheme}_{beam_mode}_{profile}_s{seed:03d}'


def table_row(r: dict) -> dict:
    m = r['metrics'] or {}
    lab = r['labels']
    return {**lab, 'theta_th_dbm': m.get('theta_th_dbm', lab.get('theta_th_dbm')), 'status': r['status'],
            'verdict': r.get('verdict'),
            **{k: m.get(k) for k in METRICS}, 'wall_s': r['wall_s'], 'attempts': r['attempts'],
            'worker': r['worker'], 'dir': r['dir'], 'key': r['key'], 'message': r['message']}


def group_label(row: dict, profiles: int) -> str:
    base = f'{row["scheme"]} {row["beam_mode"]}'
    return f'{base} {row["disturbance"]}' if profiles > 1 else base


def flown(rows: list[dict]) -> list[dict]:
    """Cells whose mission flew to the end (held its flight bounds or not): they have metrics."""
    return [r for r in rows if r['status'] in ('ok', 'cached', 'violations')]


def violated(rows: list[dict]) -> list[dict]:
    """Flown cells that missed a bound of their flight verdict."""
    return [r for r in rows if r.get('verdict') == 'violated']


def summary(rows: list[dict]) -> list[dict]:
    """Per (scheme, beam mode, profile): cells ok (flown, bounds held), cells with violations
    (flown, a bound missed), and median / mean / min / max of each metric over every flown cell."""
    out = []
    keys = sorted({(r['scheme'], r['beam_mode'], r['disturbance']) for r in rows})
    for scheme, beam, prof in keys:
        rs = [r for r in rows if (r['scheme'], r['beam_mode'], r['disturbance']) == (scheme, beam, prof)]
        ok = flown(rs)
        s: dict[str, Any] = {'scheme': scheme, 'beam_mode': beam, 'disturbance': prof, 'cells': len(rs),
                             'ok': len(ok) - len(violated(rs)), 'violations': len(violated(rs))}
        for k in METRICS:
            v = np.array([r[k] for r in ok if r[k] is not None], float)
            s[k] = ({'median': float(np.median(v)), 'mean': float(v.mean()), 'min': float(v.min()),
                     'max': float(v.max())} if v.size else None)
        out.append(s)
    return out


def plot_box(rows: list[dict], path: Path) -> None:
    """Box plots of the PANELS metrics per configuration (the figures' one style, two columns wide)."""
    import matplotlib.pyplot as plt
    from isac_bringup.figstyle import PALETTE, TWO_COLUMN_W, save, style, suptitle
    ok = flown(rows)
    n_prof = len({r['disturbance'] for r in rows})
    groups = sorted({group_label(r, n_prof) for r in ok})
    with style():
        fig, axes = plt.subplots(1, len(PANELS), figsize=(TWO_COLUMN_W, 2.6))
        for ax, (key, label) in zip(axes, PANELS):
            data = [[r[key] for r in ok if group_label(r, n_prof) == g and r[key] is not None] for g in groups]
            keep = [(g, d) for g, d in zip(groups, data) if d]
            if keep:
                ax.boxplot([d for _, d in keep], showmeans=True)
                ax.set_xticks(range(1, len(keep) + 1), [g for g, _ in keep], rotation=30, ha='right')
                # cells that missed their flight bounds, marked on their box
                bad = [(i + 1, r[key]) for i, (g, _) in enumerate(keep) for r in violated(ok)
                       if group_label(r, n_prof) == g and r[key] is not None]
                if bad:
                    ax.plot(*zip(*bad), 'x', color=PALETTE['vermillion'], ms=6, mew=1.5, linestyle='none',
                            label='completed with violations')
                    ax.legend(loc='best')
            ax.set_ylabel(label)   # the panel's quantity is its axis label: it stays under the paper style
        seeds = len({r['seed'] for r in rows})
        suptitle(fig, f'Monte-Carlo over {seeds} disturbance seeds '
                      f'({", ".join(sorted({r["disturbance"] for r in rows}))})')
        save(fig, path)   # PNG + PDF + SVG


def plot_scatter(rows: list[dict], path: Path) -> None:
    """Rate against time below threshold, one point per cell (the figures' one style, one column)."""
    import matplotlib.pyplot as plt
    from isac_bringup.figstyle import COLUMN_W, PALETTE, save, set_title, style
    ok = [r for r in flown(rows) if r['actual_avg_rate'] is not None and r['time_below_threshold_s'] is not None]
    n_prof = len({r['disturbance'] for r in rows})
    colours, markers = list(PALETTE.values())[1:], 'osD^vPX*'   # colour-blind safe, and a marker each
    with style():
        fig, ax = plt.subplots(figsize=(COLUMN_W, 2.8))
        for n, g in enumerate(sorted({group_label(r, n_prof) for r in ok})):
            rs = [r for r in ok if group_label(r, n_prof) == g]
            ax.scatter([r['time_below_threshold_s'] for r in rs], [r['actual_avg_rate'] for r in rs], label=g,
                       alpha=0.75, s=14, color=colours[n % len(colours)], marker=markers[n % len(markers)])
        bad = violated(ok)
        if bad:   # ringed: flown, but a bound of the flight verdict missed
            ax.scatter([r['time_below_threshold_s'] for r in bad], [r['actual_avg_rate'] for r in bad], s=60,
                       facecolors='none', edgecolors=PALETTE['vermillion'], linewidths=1.2,
                       label='completed with violations')
        ax.set_xlabel('time below the sensing threshold [s]')
        ax.set_ylabel('actual $R_{ave}$ [bits/s/Hz]')
        set_title(ax, 'Rate vs time below threshold, one point per seed')
        ax.legend()
        save(fig, path)   # PNG + PDF + SVG


def _fmt(s: Optional[dict]) -> str:
    return 'n/a' if s is None else f'{s["median"]:.3g} [{s["min"]:.3g}, {s["max"]:.3g}]'


def main(argv: Optional[list[str]] = None) -> int:
    ap = ArgumentParser(prog='isac study', description=__doc__.split('\n\n')[0])
    ap.add_argument('--schemes', nargs='+', default=None, choices=schemes.names(), type=checked(schemes.check_name),
                    help='schemes to run (plugins: isac_planner.schemes; default: every scheme with a vehicle model)')
    ap.add_argument('--beam-modes', nargs='+', default=['planned'], choices=['planned', 'online'],
                    help='beams in force in flight')
    ap.add_argument('--disturbance', nargs='+', default=['gale'], metavar='NAME|FILE',
                    help='disturbance profiles (config/disturbances.yaml: calm, breeze, gusty, gale, storm) or '
                         'YAML files of one profile; default gale')
    seeds = ap.add_mutually_exclusive_group()
    seeds.add_argument('--seeds', nargs='+', type=int, default=None, help='disturbance seeds (default 0..N-1)')
    seeds.add_argument('--num-seeds', type=int, default=10, help='seeds 0..N-1 (default 10)')
    ap.add_argument('--theta-th-dbm', type=float, default=None, help='gain threshold of every target [dBm] '
                    "(default: the scenario's)")
    ap.add_argument('--scenario', default='paper', help='shipped name (paper, quick) or scenario YAML')
    ap.add_argument('--params', default=None,
                    help='ROS params YAML passed to every mission (default: none, the scheme defaults)')
    ap.add_argument('--out', default='out/study', help='output directory')
    add_cluster_args(ap)
    args = ap.parse_args(argv)
    if args.schemes is None:     # disturbance studies fly a vehicle model's plan (a model-free one is no flight)
        args.schemes = [s.name for s in schemes.specs(strict=False) if s.model is not None]
    try:
        seed_list = list(args.seeds) if args.seeds is not None else list(range(args.num_seeds))
        if not seed_list:
            raise InputError('no seeds (--num-seeds must be >= 1)')
        if len(set(seed_list)) != len(seed_list):
            raise InputError('--seeds must be distinct')
        from uav_dynamics_sim.disturbances import MAX_SEED
        if any(not 0 <= s <= MAX_SEED for s in seed_list):
            raise InputError(f'--seeds must be in 0..{MAX_SEED}')
        if args.theta_th_dbm is not None and not math.isfinite(args.theta_th_dbm):
            raise InputError('--theta-th-dbm must be a finite number')
        scenario, params = load_inputs(args)
        check_mission_inputs(params, args.params or '', schemes=args.schemes, seeds=seed_list,
                             beam_modes=args.beam_modes)
        profiles = [resolve_disturbance(d) for d in args.disturbance]
        if len({p['name'] for p in profiles}) != len(profiles):
            raise InputError('--disturbance: profile names must be distinct')
    except InputError as exc:
        print(f'isac study: error: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    say = lambda text: print(f'[study] {text}', flush=True)   # noqa: E731
    commit = client_commit(say)
    configs = []
    for scheme in args.schemes:
        for beam in args.beam_modes:
            for prof in profiles:
                for seed in seed_list:
                    configs.append(CellConfig(
                        name=cell_name(scheme, beam, prof['name'], seed), scheme=scheme, scenario=scenario,
                        theta_th_dbm=args.theta_th_dbm, beam_mode=beam, params=params, disturbance=prof,
                        seed=seed, commit=commit, timeout_s=args.timeout, fly_infeasible=args.fly_infeasible,
                        labels={'scheme': scheme, 'beam_mode': beam, 'disturbance': prof['name'], 'seed': seed,
                                'theta_th_dbm': args.theta_th_dbm}))
    say(f'{len(configs)} cells: {", ".join(args.schemes)} x beams {", ".join(args.beam_modes)} x '
        f'{", ".join(p["name"] for p in profiles)} x {len(seed_list)} seeds')
    runner = CellRunner('study', out, scheduler=args.scheduler, jobs=args.jobs, say=say)
    try:
        results = runner.run(configs)
    except InputError as exc:   # the scheduler or a worker cannot run the project: nothing submitted
        print(f'isac study: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:
        print(f'isac study: error: {exc}', file=sys.stderr)
        return 1
    rows = [table_row(r) for r in results]
    write_csv(out / 'study.csv', rows, FIELDS)
    summ = summary(rows)
    (out / 'study.json').write_text(json.dumps({'cells': rows, 'summary': summ}, indent=2))
    plot_box(rows, out / 'study_box.png')
    plot_scatter(rows, out / 'study_scatter.png')
    for s in summ:
        say(f'{s["scheme"]} {s["beam_mode"]} {s["disturbance"]}: {s["ok"]}/{s["cells"]} ok, {s["violations"]} '
            f'completed with violations; median [min, max] over the flown cells '
            f'R_ave {_fmt(s["actual_avg_rate"])}, below threshold {_fmt(s["time_below_threshold_s"])} s, '
            f'final error {_fmt(s["final_position_error_m"])} m, max tracking error '
            f'{_fmt(s["tracking_max_error_m"])} m')
    return report_written(say, [out / 'study.csv', out / 'study.json', out / 'study_box.png',
                                out / 'study_scatter.png'], rows)


if __name__ == '__main__':
    sys.exit(main())
