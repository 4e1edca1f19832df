"""`isac compare RUN [RUN ...] [--out DIR]`: the paper's comparison figures from several
mission runs (each RUN a mission output directory or a bag):

- Fig. 5: planned trajectories of every scheme;
- Fig. 6: planned vs actual trajectories;
- Fig. 8: received beam-pattern gain over time at the target nearest (500, 600), actual
  (solid) per scheme, with the threshold;
and OUT/comparison.json with the headline metrics of each run side by side.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Optional

import numpy as np

COLORS = {'P0': 'tab:red', 'P1': 'tab:blue', 'P2': 'tab:green'}
HEADLINE = ('scheme', 'theta_th_dbm', 'planned_avg_rate', 'actual_avg_rate', 'min_gain_margin_db',
            'time_below_threshold_s', 'tracking_rms_error_m', 'tracking_max_error_m', 'final_position_error_m',
            'max_speed_mps', 'planning_wall_time_s', 'flight_wall_time_s')


def _bag_of(run: Path) -> Path:
    return run / 'bag' if (run / 'bag').is_dir() else run


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog='isac compare', description=__doc__.split('\n\n')[0])
    ap.add_argument('runs', nargs='+', help='mission output directories (or bags)')
    ap.add_argument('--out', default='out/compare')
    args = ap.parse_args(argv)
    from isac_bringup.analyze import AnalysisError, load_mission
    from isac_bringup.metrics import FIG8_POINT, compute, mission_time, time_alignment
    runs: list[tuple[Any, dict]] = []
    for r in args.runs:
        bag = _bag_of(Path(r))
        if not bag.exists():
            print(f'isac compare: {bag} not found', file=sys.stderr)
            return 2
        try:
            data = load_mission(bag)
        except AnalysisError as exc:
            print(f'isac compare: {exc}', file=sys.stderr)
            return 2
        runs.append((data, compute(data)))
    out = Path(args.out)
    (out / 'figures').mkdir(parents=True, exist_ok=True)
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    def scene(ax: Any, scn: dict) -> None:
        ax.scatter(scn['users'][:, 0], scn['users'][:, 1], marker='^', c='k', s=40, label='users')
        ax.scatter(scn['targets'][:, 0], scn['targets'][:, 1], marker='x', c='gray', s=20, label='targets')
        ax.plot(*scn['start'][:2], 'ks', ms=8, label='start')
        ax.plot(*scn['goal'][:2], 'k*', ms=12, label='goal')
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        ax.set_aspect('equal', adjustable='datalim')
        ax.grid(alpha=0.3)

    scn = next((d.scenario for d, _ in runs if d.scenario is not None), None)
    # Fig. 5: planned trajectories
    fig, ax = plt.subplots(figsize=(7, 6))
    for d, m in runs:
        if d.waypoints is not None:
            p = d.waypoints['position']
            ax.plot(p[:, 0], p[:, 1], '-', color=COLORS.get(m['scheme']), label=f"{m['scheme']} planned")
    if scn is not None:
        scene(ax, scn)
    ax.set_title('Planned trajectories (paper Fig. 5)')
    ax.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    fig.savefig(out / 'figures' / 'fig5_planned_trajectories.png', dpi=120)
    plt.close(fig)
    # Fig. 6: planned vs actual
    fig, ax = plt.subplots(figsize=(7, 6))
    for d, m in runs:
        c = COLORS.get(m['scheme'])
        if d.waypoints is not None:
            p = d.waypoints['position']
            ax.plot(p[:, 0], p[:, 1], '--', color=c, alpha=0.7, label=f"{m['scheme']} planned")
        if d.odometry is not None:
            q = d.odometry.values['position']
            ax.plot(q[:, 0], q[:, 1], '-', color=c, label=f"{m['scheme']} actual")
    if scn is not None:
        scene(ax, scn)
    ax.set_title('Planned vs actual trajectories (paper Fig. 6)')
    ax.legend(fontsize=8, loc='upper left', bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    fig.savefig(out / 'figures' / 'fig6_planned_vs_actual.png', dpi=120)
    plt.close(fig)
    # Fig. 8: gain at the target nearest (500, 600)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    th_line = None
    for d, m in runs:
        if d.gains is None or d.scenario is None:
            continue
        j = int(np.argmin(np.hypot(d.scenario['targets'][:, 0] - FIG8_POINT[0],
                                   d.scenario['targets'][:, 1] - FIG8_POINT[1])))
        t0, _ = time_alignment(d)
        t = mission_time(d.gains.stamp_s, t0)
        ax.semilogy(t, d.gains.values['gains'][:, j], '-', color=COLORS.get(m['scheme']),
                    label=f"{m['scheme']} actual")
        th_line = float(d.scenario['gain_thresholds_w'][j])
    if th_line is not None:
        ax.axhline(th_line, color='k', ls=':', label='threshold')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('received beam-pattern gain [W]')
    ax.set_title('Received beam-pattern gain at the target nearest (500, 600) (paper Fig. 8)')
    ax.grid(alpha=0.3, which='both')
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / 'figures' / 'fig8_beam_pattern_gain.png', dpi=120)
    plt.close(fig)
    table = [{k: m.get(k) for k in HEADLINE} | {'run': str(r)} for (_, m), r in zip(runs, args.runs)]
    (out / 'comparison.json').write_text(json.dumps(table, indent=2, default=float))
    for row in table:
        print('  '.join(f'{k}={row[k]:.4g}' if isinstance(row[k], float) else f'{k}={row[k]}' for k in HEADLINE))
    print(f'wrote {out / "comparison.json"} and 3 figures in {out / "figures"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
