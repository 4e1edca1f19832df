"""`isac study`: Monte-Carlo over the plant's disturbance seeds for chosen schemes and beam
modes, each cell a whole `isac mission` run as a Dask task (embedded LocalCluster by default,
any cluster with --scheduler).

Cells: scheme x beam mode x disturbance profile x seed; one profile and one seed fix the
wind, gusts, odometry noise and motor lag of a flight (config/disturbances.yaml), so every
cell is reproducible. Per cell: the flown (actual) R_ave, the time any target is below its
threshold, the minimum gain margin, the final and the maximum tracking error. Writes
OUT/study.csv (one row per cell), OUT/study.json (cells + per-group summary),
OUT/study_box.png (box plots per scheme and beam mode) and OUT/study_scatter.png (rate vs
time below threshold). A cell whose flight missed a bound of its verdict (isac_analysis.verdict)
is counted apart (`violations` per group, column `verdict`) and marked in both figures.
Finished cells are reused, failed ones retried once, then reported.

A world that changes (``--world walk drive ...``, ``--modes frozen online oracle``, ``--tasks FILE``):
each cell flies in the world profile's seeded world (the seed drives the world and the plant, each
with its own stream). ``frozen`` = the pre-flight plan and its beams for the take-off positions
(no --online, beams planned; added tasks are requested but the beams ignore them); ``online`` = the
online graph (--online, beams re-solved in flight for the users' reports and the active tasks);
``oracle`` = one plan knowing the users' true future tracks (--oracle), flown with its planned
beams in the same world and disturbance (a reference, not a strict bound). Without --modes the
cells are the beam modes of ``--beam-modes`` as before.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Optional

import numpy as np

from isac_tools.cells import CellConfig
from isac_common.cliargs import ArgumentParser, checked
from isac_planner import schemes
from isac_tools.cluster import (CellRunner, InputError, add_cluster_args, client_commit, load_inputs,
                                  report_written, write_csv)
from isac_tools.sweep import check_mission_inputs, resolve_disturbance

METRICS = ('planned_avg_rate', 'actual_avg_rate', 'time_below_threshold_s', 'min_gain_margin_db',
           'final_position_error_m', 'tracking_max_error_m', 'tracking_rms_error_m')
# a mode of a world study: (beam mode, --online, --oracle)
MODES = {'frozen': ('planned', False, False), 'online': ('online', True, False), 'oracle': ('planned', False, True)}
FIELDS = ['scheme', 'beam_mode', 'mode', 'world', 'disturbance', 'seed', 'theta_th_dbm', 'status', 'verdict', *METRICS, 'wall_s',
          'attempts', 'worker', 'dir', 'key', 'message']
# what the figures show: (metric, axis label)
PANELS = (('actual_avg_rate', 'actual R_ave [bits/s/Hz]'), ('time_below_threshold_s', 'time below threshold [s]'),
          ('final_position_error_m', 'final position error [m]'), ('tracking_max_error_m', 'max tracking error [m]'))


def cell_name(scheme: str, beam_mode: str, profile: str, seed: int, world: Optional[str] = None) -> str:
    """``beam_mode``: the beam mode, or the mode of a world study."""
    base = f'{scheme}_{beam_mode}_{profile}'
    return f'{base}_{world}_s{seed:03d}' if world else f'{base}_s{seed:03d}'


def table_row(r: dict) -> dict:
    m = r['metrics'] or {}
    lab = r['labels']
    return {**lab, 'theta_th_dbm': m.get('theta_th_dbm', lab.get('theta_th_dbm')), 'status': r['status'],
            'verdict': r.get('verdict'),
            **{k: m.get(k) for k in METRICS}, 'wall_s': r['wall_s'], 'attempts': r['attempts'],
            'worker': r['worker'], 'dir': r['dir'], 'key': r['key'], 'message': r['message']}


def group_label(row: dict, profiles: int) -> str:
    base = f'{row["scheme"]} {row.get("mode") or row["beam_mode"]}'
    if row.get('world'):
        base += f' {row["world"]}'
    return f'{base} {row["disturbance"]}' if profiles > 1 else base


def _group_key(r: dict) -> tuple:
    return (r['scheme'], r.get('mode') or '', r['beam_mode'], r.get('world') or '', r['disturbance'])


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
    for key in sorted({_group_key(r) for r in rows}):
        scheme, mode, beam, world, prof = key
        rs = [r for r in rows if _group_key(r) == key]
        ok = flown(rs)
        s: dict[str, Any] = {'scheme': scheme, 'mode': mode or None, 'beam_mode': beam, 'world': world or None,
                             'disturbance': prof, 'cells': len(rs),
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
    from isac_analysis.figstyle import PALETTE, TWO_COLUMN_W, save, style, suptitle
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
    from isac_analysis.figstyle import COLUMN_W, PALETTE, save, set_title, style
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


def check_worlds(names: Optional[list[str]]) -> list[Optional[str]]:
    """The world profiles of the cells ([None]: none given, the params file's); InputError for an
    unknown or repeated name."""
    if names is None:
        return [None]
    from isac_common.world import world_names
    known = world_names()
    bad = [n for n in names if n not in known]
    if bad:
        raise InputError(f'--world: unknown profile {bad[0]!r} (known: {", ".join(known)})')
    if len(set(names)) != len(names):
        raise InputError('--world: profile names must be distinct')
    return list(names)


def load_tasks(path: Optional[str]) -> Optional[list]:
    """The sensing-task requests of ``--tasks FILE`` (the format of `isac mission --tasks`, checked
    as the mission checks it: isac_common.task_requests), shipped to every cell as data (the file's
    entries); None without the option."""
    if path is None:
        return None
    from isac_common.errors import InputError as FileInputError
    from isac_common.files import read_mapping
    from isac_common.task_requests import parse_task_requests
    try:
        body = read_mapping(path, what='tasks file')
        parse_task_requests(body)
    except FileInputError as exc:
        raise InputError(f'--tasks {path}: {exc}')
    return list(body['tasks'])


def rate_over_time(row: dict) -> Optional[tuple[np.ndarray, np.ndarray]]:
    """(t, weighted sum rate) of a flown cell: its figures/user_rates_true.csv (rates at the users'
    true positions), else figures/user_rates.csv (the monitor's, for a world without ground truth)."""
    if row['status'] not in ('ok', 'cached', 'violations') or not row.get('dir'):
        return None
    import csv
    for name in ('user_rates_true.csv', 'user_rates.csv'):
        f = Path(row['dir']) / 'figures' / name
        if f.is_file():
            with f.open(newline='') as fh:
                rows = list(csv.DictReader(fh))
            if rows:
                return (np.array([float(r['t_s']) for r in rows]),
                        np.array([float(r['weighted_sum_rate_bps_hz']) for r in rows]))
    return None


def plot_rate_over_time(rows: list[dict], path: Path) -> Optional[Path]:
    """Median over the seeds of the flown weighted sum rate over time, one line per mode (and scheme,
    world), the seeds' interquartile range shaded: where a mode gains or loses during the flight."""
    import matplotlib.pyplot as plt
    from isac_analysis.figstyle import PALETTE, TWO_COLUMN_W, save, set_title, style
    n_prof = len({r['disturbance'] for r in rows})
    series: dict[str, list] = {}
    for r in rows:
        rt = rate_over_time(r)
        if rt is not None:
            series.setdefault(group_label(r, n_prof), []).append(rt)
    if not series:
        return None
    colours = list(PALETTE.values())[1:]
    with style():
        fig, ax = plt.subplots(figsize=(TWO_COLUMN_W, 2.8))
        for n, (g, runs) in enumerate(sorted(series.items())):
            t = runs[0][0]
            ys = np.array([np.interp(t, tt, yy) for tt, yy in runs])
            c = colours[n % len(colours)]
            ax.plot(t, np.median(ys, axis=0), color=c, label=f'{g} ({len(runs)} seeds)')
            if len(runs) > 1:
                ax.fill_between(t, *np.percentile(ys, [25, 75], axis=0), color=c, alpha=0.2, linewidth=0)
        ax.set_xlabel('mission time [s]')
        ax.set_ylabel(r'$\sum_m \rho_m R_m$ [bits/s/Hz]')
        set_title(ax, 'Flown weighted sum rate over time (median and interquartile range over seeds)')
        ax.legend()
        save(fig, path)   # PNG + PDF + SVG
    return path


def _fmt(s: Optional[dict]) -> str:
    return 'n/a' if s is None else f'{s["median"]:.3g} [{s["min"]:.3g}, {s["max"]:.3g}]'


def main(argv: Optional[list[str]] = None) -> int:
    ap = ArgumentParser(prog='isac study', description=__doc__.split('\n\n')[0])
    ap.add_argument('--schemes', nargs='+', default=None, choices=schemes.names(), type=checked(schemes.check_name),
                    help='schemes to run (plugins: isac_planner.schemes; default: every scheme with a vehicle model)')
    ap.add_argument('--beam-modes', nargs='+', default=['planned'], choices=['planned', 'online'],
                    help='beams in force in flight (cells without --modes)')
    ap.add_argument('--modes', nargs='+', default=None, choices=list(MODES),
                    help='modes of a world study: frozen (pre-flight plan and beams), online (the online graph), '
                         'oracle (a plan knowing the true user tracks); default: none, the --beam-modes cells')
    ap.add_argument('--world', nargs='+', default=None, metavar='NAME',
                    help='world profiles (static, walk, drive, churn: config/worlds.yaml); default: the params file\'s')
    ap.add_argument('--plan-cache', default=None, metavar='DIR',
                    help='a plan cache shared by the cells (`isac mission --plan-cache`): cells with the same '
                         'scenario, parameters and code fly one plan computed once (e.g. every seed of a frozen '
                         'or online mode); default: every cell plans')
    ap.add_argument('--tasks', default=None, metavar='FILE',
                    help='sensing tasks every cell requests in flight (the format of `isac mission --tasks`; default: none)')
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
        worlds = check_worlds(args.world)
        tasks = load_tasks(args.tasks)
        if args.modes is not None and len(set(args.modes)) != len(args.modes):
            raise InputError('--modes must be distinct')
        if args.modes is not None and 'oracle' in args.modes:
            from isac_common.world import world_profile
            for w in worlds:   # what `isac mission --oracle` refuses, refused before any cell
                kind = world_profile(w).kind if w else 'static'
                if kind in ('static', 'churn'):
                    raise InputError(f'--modes oracle needs a world whose users move (walk, drive), not '
                                     f'{w or "the default static world"} ({kind})')
        if len({p['name'] for p in profiles}) != len(profiles):
            raise InputError('--disturbance: profile names must be distinct')
    except InputError as exc:
        print(f'isac study: error: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    say = lambda text: print(f'[study] {text}', flush=True)   # noqa: E731
    commit = client_commit(say)
    # (label, beam mode, --online, --oracle) of each cell kind
    kinds = ([(m, *MODES[m]) for m in args.modes] if args.modes is not None
             else [(None, b, False, False) for b in args.beam_modes])
    configs = []
    for scheme in args.schemes:
        for mode, beam, online, oracle in kinds:
            for world in worlds:
                for prof in profiles:
                    for seed in seed_list:
                        configs.append(CellConfig(
                            name=cell_name(scheme, mode or beam, prof['name'], seed, world), scheme=scheme,
                            scenario=scenario, theta_th_dbm=args.theta_th_dbm, beam_mode=beam, params=params,
                            disturbance=prof, seed=seed, commit=commit, timeout_s=args.timeout,
                            fly_infeasible=args.fly_infeasible, world=world, online=online, oracle=oracle,
                            tasks=tasks, plan_cache=str(Path(args.plan_cache).resolve()) if args.plan_cache else None,
                            labels={'scheme': scheme, 'beam_mode': beam, 'mode': mode, 'world': world,
                                    'disturbance': prof['name'], 'seed': seed, 'theta_th_dbm': args.theta_th_dbm}))
    what = f'modes {", ".join(args.modes)}' if args.modes is not None else f'beams {", ".join(args.beam_modes)}'
    say(f'{len(configs)} cells: {", ".join(args.schemes)} x {what} x '
        + (f'worlds {", ".join(w for w in worlds if w)} x ' if any(worlds) else '')
        + f'{", ".join(p["name"] for p in profiles)} x {len(seed_list)} seeds')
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
    written = [out / 'study.csv', out / 'study.json', out / 'study_box.png', out / 'study_scatter.png']
    if args.modes is not None or any(worlds):
        over_time = plot_rate_over_time(rows, out / 'study_rate_over_time.png')
        if over_time is not None:
            written.append(over_time)
    for s in summ:
        say(f'{s["scheme"]} {s["mode"] or s["beam_mode"]}{" " + s["world"] if s["world"] else ""} {s["disturbance"]}: {s["ok"]}/{s["cells"]} ok, {s["violations"]} '
            f'completed with violations; median [min, max] over the flown cells '
            f'R_ave {_fmt(s["actual_avg_rate"])}, below threshold {_fmt(s["time_below_threshold_s"])} s, '
            f'final error {_fmt(s["final_position_error_m"])} m, max tracking error '
            f'{_fmt(s["tracking_max_error_m"])} m')
    return report_written(say, written, rows)


if __name__ == '__main__':
    sys.exit(main())
