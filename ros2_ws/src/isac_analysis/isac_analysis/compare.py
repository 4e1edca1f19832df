"""`isac compare RUN [RUN ...] [--out DIR]`: the paper's comparison figures from several
mission runs (each RUN a mission output directory, a bag directory or its .mcap file):

- Fig. 5: planned trajectories of every run;
- Fig. 6: planned vs actual trajectories;
- Fig. 8: received beam-pattern gain [dBm] over mission time at the target nearest the
  Fig. 8 point (500, 600) m, actual per run, with Theta_th;
- worst-target margin [dB] over mission time per run, violation intervals shaded;
each as PNG, PDF and SVG with the plotted series as CSV (OUT/figures/), plus
OUT/comparison.json (the headline metrics side by side) and OUT/results.md (the
results table of :mod:`isac_analysis.results_table` when the runs have metrics.json).
Every run has its own colour, marker and line style (Okabe-Ito palette), and the schemes
are drawn P2, P1, P0 from the bottom up, so no run hides another.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Optional

import numpy as np

from isac_common.cliargs import RUNTIME_ERROR, USAGE_ERROR, ArgumentParser, fail, output_dir_error

HEADLINE = ('scheme', 'theta_th_dbm', 'planned_avg_rate', 'actual_avg_rate', 'planned_min_margin_db',
            'min_gain_margin_db', 'time_below_threshold_s', 'tracking_rms_error_m', 'tracking_max_error_m',
            'final_position_error_m', 'max_speed_mps', 'planning_wall_time_s', 'flight_wall_time_s')


def _label(m: dict, run: str, beam_mode: Optional[str]) -> str:
    from isac_analysis.bag_io import bag_directory
    name = bag_directory(Path(run)).resolve().parent.name   # the mission folder's name
    base = m.get('scheme') or name
    return (f'{base} ({name})' if name != base else base) + (', online beams' if beam_mode == 'online' else '')


def main(argv: Optional[list[str]] = None) -> int:
    ap = ArgumentParser(prog='isac compare', description=__doc__.split('\n\n')[0] + (
        '\nExit codes: 0 done, 2 bad input (a RUN missing or not a mission bag), 1 output not written.'))
    ap.add_argument('runs', nargs='+', metavar='RUN',
                    help='mission output directories, bag directories or .mcap/.db3 files')
    ap.add_argument('--out', default='out/compare', help='output directory (figures/, comparison.json, results.md)')
    from isac_analysis.figstyle import STYLES
    ap.add_argument('--style', choices=STYLES, default='default',
                    help='figure style (isac_analysis.figstyle): paper draws no titles')
    args = ap.parse_args(argv)
    if output_dir_error(args.out):
        return fail('isac compare', output_dir_error(args.out), USAGE_ERROR)
    from isac_analysis.analyze import AnalysisError, load_mission
    from isac_analysis.bag_io import BagError, bag_directory
    from isac_analysis.metrics import compute
    runs: list[tuple[Any, dict, str, Optional[str]]] = []
    for r in args.runs:
        bag = bag_directory(Path(r))
        if not bag.exists():
            return fail('isac compare', f'run {r}: {bag} not found', USAGE_ERROR)
        try:
            data = load_mission(bag)
        except (AnalysisError, BagError) as exc:
            return fail('isac compare', f'run {r}: {exc}', USAGE_ERROR)
        beam_mode = None
        params = bag.resolve().parent / 'params.yaml'
        if params.is_file():
            import yaml
            try:
                beam_mode = (yaml.safe_load(params.read_text()) or {}).get('isac_beamformer', {}) \
                    .get('ros__parameters', {}).get('beam_mode')
            except (yaml.YAMLError, AttributeError):
                beam_mode = None
        runs.append((data, compute(data), r, beam_mode))
    out = Path(args.out)
    try:
        (out / 'figures').mkdir(parents=True, exist_ok=True)
        files = draw(runs, out / 'figures', args.style)
        from isac_analysis.animation import compare_figures   # the runs' flights side by side (GIF)
        files += compare_figures([(bag_directory(Path(r)), d, m) for d, m, r, _ in runs], out / 'figures')
        table = [{k: m.get(k) for k in HEADLINE} | {'run': r, 'beam_mode': bm} for _, m, r, bm in runs]
        (out / 'comparison.json').write_text(json.dumps(table, indent=2, default=float) + '\n')
        from isac_analysis.results_table import collect, render
        rows = collect([Path(r) for r in args.runs])
        if rows:
            (out / 'results.md').write_text(render(rows))
    except OSError as exc:
        return fail('isac compare', str(exc), RUNTIME_ERROR)
    for row in table:
        print('  '.join(f'{k}={row[k]:.4g}' if isinstance(row[k], float) else f'{k}={row[k]}' for k in HEADLINE))
    pngs = [f for f in files if f.suffix == '.png']
    print(f'wrote {out / "comparison.json"} and {len(pngs)} figures (PNG, PDF, SVG; data CSV) in {out / "figures"}')
    return 0


def draw(runs: list[tuple[Any, dict, str, Optional[str]]], outdir: Path, style_name: str = 'default') -> list[Path]:
    """The comparison figures of ``runs`` (data, metrics, name, beam mode) into ``outdir``
    (``style_name`` ``paper``: without titles)."""
    import matplotlib.pyplot as plt

    from isac_analysis.metrics import FIG8_POINT, actual_margins, fig8_targets, mission_time, time_alignment, to_dbm
    from isac_analysis.figstyle import scheme_draw_order, scheme_style
    from isac_analysis.plots import COLUMN_W, PALETTE, save, set_title, style, write_csv
    extra = [PALETTE['purple'], PALETTE['sky'], PALETTE['orange'], PALETTE['black']]
    order = sorted(range(len(runs)), key=lambda i: (scheme_draw_order(runs[i][1].get('scheme')), i))
    styles = {}
    seen: set = set()
    for n, i in enumerate(order):
        scheme = runs[i][1].get('scheme')
        c, mk, ls = scheme_style(scheme) or (extra[n % len(extra)], 'D', ':')
        if runs[i][3] == 'online' or (scheme, runs[i][3]) in seen:   # a second run of a scheme: its own look
            c, mk, ls = extra[n % len(extra)], 'vDPX'[n % 4], ':'
        seen.add((scheme, runs[i][3]))
        styles[i] = dict(color=c, marker=mk, ls=ls, zorder=2 + n, lw=1.4 - 0.25 * min(n, 3))
    scn = next((d.scenario for d, *_ in runs if d.scenario is not None), None)
    made: list[Path] = []

    def scene(ax: Any) -> None:
        if scn is None:
            return
        ax.scatter(scn['users'][:, 0], scn['users'][:, 1], marker='^', c=PALETTE['green'], s=18, label='users',
                   zorder=10)
        for k, (x, y) in enumerate(scn['users'][:, :2]):
            ax.annotate(f'u{k}', (x, y), xytext=(2, 2), textcoords='offset points', fontsize=6)
        ax.scatter(scn['targets'][:, 0], scn['targets'][:, 1], marker='+', c=PALETTE['black'], s=10, lw=0.6,
                   label='targets', zorder=10)
        ax.scatter(*scn['start'][:2], marker='s', c=PALETTE['black'], s=18, label='start', zorder=10)
        ax.scatter(*scn['goal'][:2], marker='*', c=PALETTE['black'], s=40, label='goal', zorder=10)
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        ax.set_aspect('equal', adjustable='datalim')

    def every(n: int) -> int:
        return max(1, n // 10)

    def map_done(fig: Any, ax: Any, title: str, cols: dict[str, Any], csv_name: str, png_name: str) -> list[Path]:
        """A trajectory map: the scene, the title, the legend below; its data (CSV) and files."""
        scene(ax)
        set_title(ax, title)
        fig.legend(loc='outside lower center', ncol=3, frameon=False)
        write_csv(outdir / csv_name, cols)
        return save(fig, outdir / png_name)

    with style(style_name):
        # Fig. 5: planned trajectories
        fig, ax = plt.subplots(figsize=(COLUMN_W, 3.4))
        cols: dict[str, Any] = {}
        for i in order:
            d, m, r, bm = runs[i]
            if d.waypoints is not None:
                p = d.waypoints['position']
                ax.plot(p[:, 0], p[:, 1], markevery=every(len(p)), label=f'{_label(m, r, bm)} planned', **styles[i])
                cols.update({f'run{i}_t_s': d.waypoints['t'], f'run{i}_x_m': p[:, 0], f'run{i}_y_m': p[:, 1]})
        made += map_done(fig, ax, 'Planned trajectories (paper Fig. 5)', cols, 'fig5_planned_trajectories.csv',
                         'fig5_planned_trajectories.png')
        # Fig. 6: planned vs actual
        fig, ax = plt.subplots(figsize=(COLUMN_W, 3.4))
        cols = {}
        for i in order:
            d, m, r, bm = runs[i]
            st = dict(styles[i])
            if d.waypoints is not None:
                p = d.waypoints['position']
                ax.plot(p[:, 0], p[:, 1], color=st['color'], ls=':', lw=0.8, zorder=st['zorder'],
                        label=f'{_label(m, r, bm)} planned')
            if d.odometry is not None:
                q = d.odometry.values['position']
                ax.plot(q[:, 0], q[:, 1], markevery=every(len(q)), label=f'{_label(m, r, bm)} actual', **st)
                cols.update({f'run{i}_x_m': q[:, 0], f'run{i}_y_m': q[:, 1]})
        made += map_done(fig, ax, 'Planned (dotted) vs actual trajectories (paper Fig. 6)', cols,
                         'fig6_actual_trajectories.csv', 'fig6_planned_vs_actual.png')
        # Fig. 8: gain at the target nearest the Fig. 8 point, in dBm
        fig, ax = plt.subplots(figsize=(COLUMN_W, 2.5))
        cols = {}
        th_dbm, target = None, None
        for i in order:
            d, m, r, bm = runs[i]
            if d.gains is None or d.scenario is None:
                continue
            j, _tied = fig8_targets(d.scenario['targets'])
            t = mission_time(d.gains.stamp_s, time_alignment(d)[0])
            g = to_dbm(d.gains.values['gains'][:, j])
            ax.plot(t, g, markevery=every(len(t)), label=f'{_label(m, r, bm)} actual', **styles[i])
            cols.update({f'run{i}_t_s': t, f'run{i}_gain_dbm': g})
            th_dbm, target = float(to_dbm(d.scenario['gain_thresholds_w'][j])), (j, d.scenario['targets'][j])
        if th_dbm is not None:
            ax.axhline(th_dbm, color=PALETTE['black'], lw=0.8, label='$\\Theta_{th}$')
        ax.set_xlabel('mission time [s]')
        ax.set_ylabel('received beam-pattern gain [dBm]')
        where = (f'target {target[0]} at ({target[1][0]:g}, {target[1][1]:g}) m' if target is not None else 'target')
        set_title(ax, f'Gain at {where},\nnearest the Fig. 8 point ({FIG8_POINT[0]:g}, {FIG8_POINT[1]:g}) m '
                     '(paper Fig. 8)')
        ax.legend(loc='best', frameon=True, framealpha=0.8)
        write_csv(outdir / 'fig8_beam_pattern_gain.csv', cols)
        made += save(fig, outdir / 'fig8_beam_pattern_gain.png')
        # worst-target margin, every run
        fig, ax = plt.subplots(figsize=(COLUMN_W, 2.5))
        cols = {}
        for i in order:
            d, m, r, bm = runs[i]
            am = actual_margins(d, time_alignment(d)[0])
            if am is None:
                continue
            t, mar = am
            w = mar.min(axis=1)
            ax.plot(t, w, markevery=every(len(t)), label=_label(m, r, bm), **styles[i])
            for iv in m.get('violation_intervals') or []:
                ax.axvspan(iv['start_s'], iv['end_s'], color=styles[i]['color'], alpha=0.15, lw=0)
            cols.update({f'run{i}_t_s': t, f'run{i}_worst_margin_db': w, f'run{i}_worst_target': mar.argmin(axis=1)})
        ax.axhline(0.0, color=PALETTE['black'], lw=0.8, label='$\\Theta_{th}$ (0 dB)')
        ax.set_xlabel('mission time [s]')
        ax.set_ylabel('worst-target margin [dB]')
        set_title(ax, 'Worst-target sensing margin (shaded: below $\\Theta_{th}$)')
        ax.legend(loc='best', frameon=True, framealpha=0.8)
        write_csv(outdir / 'worst_margin.csv', cols)
        made += save(fig, outdir / 'worst_margin.png')
    return made


if __name__ == '__main__':
    sys.exit(main())
