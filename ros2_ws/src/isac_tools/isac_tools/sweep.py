"""`isac sweep`: average rate vs the gain threshold Theta_th for each scheme (paper Fig. 9),
planned and actual, each cell a whole `isac mission` run as a Dask task in its worker's own
ROS domain (embedded LocalCluster by default, any cluster with --scheduler).

Resumable: a cell whose directory holds metrics.json and the same key (full configuration,
commit and seed) is not recomputed; a failed cell is retried once on another worker, then
reported. A cell whose flight missed a bound of its verdict (isac_analysis.verdict) has status
`violations` (column `verdict`: violated, also when reused) and is ringed in the figure.
Writes OUT/sweep.csv, OUT/sweep.json and OUT/sweep.png (+ .pdf, .svg).
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any, Optional, Sequence

from isac_tools.cells import CellConfig
from isac_common.cliargs import ArgumentParser, checked
from isac_planner import schemes
from isac_tools.cluster import (CellRunner, InputError, add_cluster_args, client_commit, load_inputs,
                                  report_written, write_csv)

DEFAULT_THRESHOLDS_DBM = (-40.0, -30.0, -25.0, -20.0, -15.0, -10.0)   # Fig. 9 up to where plans fail
FIELDS = ['scheme', 'theta_th_dbm', 'status', 'verdict', 'planned_avg_rate', 'actual_avg_rate', 'min_gain_margin_db',
          'time_below_threshold_s', 'tracking_rms_error_m', 'wall_s', 'dir', 'message', 'disturbance', 'seed',
          'attempts', 'worker', 'key']


def cell_name(scheme: str, theta_dbm: float) -> str:
    return f'{scheme}_{theta_dbm:+.1f}dBm'.replace('+', 'p').replace('-', 'm')


def _report(row: dict) -> None:
    print(f'[sweep] {row["scheme"]} {row["theta_th_dbm"]:+.1f} dBm: {row["status"]}'
          + (' (completed with violations)' if row['status'] == 'cached' and row['verdict'] == 'violated' else '')
          + ' planned '
          f'{row.get("planned_avg_rate")} actual {row.get("actual_avg_rate")} ({row["wall_s"]} s)', flush=True)


def _rates(m: Optional[dict]) -> dict:
    m = m or {}
    return {'planned_avg_rate': m.get('planned_avg_rate'), 'actual_avg_rate': m.get('actual_avg_rate'),
            'min_gain_margin_db': m.get('min_gain_margin_db'),
            'time_below_threshold_s': m.get('time_below_threshold_s'),
            'tracking_rms_error_m': m.get('tracking_rms_error_m')}


def table_row(r: dict) -> dict:
    lab = r['labels']
    return {'scheme': lab['scheme'], 'theta_th_dbm': lab['theta_th_dbm'], 'status': r['status'],
            'verdict': r.get('verdict'),
            **_rates(r['metrics']), 'wall_s': r['wall_s'], 'dir': r['dir'], 'message': r['message'],
            'disturbance': lab['disturbance'], 'seed': lab['seed'], 'attempts': r['attempts'],
            'worker': r['worker'], 'key': r['key']}


def plot(rows: list[dict], path: Path) -> None:
    """Fig. 9 in the figures' conventions (isac_analysis.plots): PNG + PDF + SVG, one column wide."""
    import matplotlib.pyplot as plt

    from isac_analysis.figstyle import scheme_label, scheme_style
    from isac_analysis.plots import COLUMN_W, save, style
    with style():
        fig, ax = plt.subplots(figsize=(COLUMN_W, 2.8))
        for scheme in sorted({r['scheme'] for r in rows}):
            rs = sorted((r for r in rows if r['scheme'] == scheme and r.get('planned_avg_rate') is not None),
                        key=lambda r: r['theta_th_dbm'])
            if not rs:
                continue
            color, marker, _ls = scheme_style(scheme) or ('k', 'D', ':')
            label = scheme_label(scheme)
            th = [r['theta_th_dbm'] for r in rs]
            ax.plot(th, [r['planned_avg_rate'] for r in rs], '-', marker=marker, color=color, label=f'{label} planned')
            ax.plot(th, [r['actual_avg_rate'] for r in rs], '--', marker=marker, mfc='none', color=color,
                    label=f'{label} actual')
        # infeasible cells are marked, not dropped: the plan misses the threshold somewhere (margin < 0)
        # or the cell has no plan at all (drawn on the axis)
        bad = [r for r in rows if r.get('planned_avg_rate') is None
               or (r.get('min_gain_margin_db') is not None and r['min_gain_margin_db'] < 0)]
        if bad:
            ax.plot([r['theta_th_dbm'] for r in bad], [r.get('planned_avg_rate') or 0.0 for r in bad], 'x',
                    color='k', ms=8, mew=1.5, linestyle='none', label='threshold not met (infeasible)')
        # flown, but the flight missed a bound of its verdict (isac_analysis.verdict): ringed
        missed = [r for r in rows if r.get('verdict') == 'violated' and r.get('actual_avg_rate') is not None]
        if missed:
            ax.plot([r['theta_th_dbm'] for r in missed], [r['actual_avg_rate'] for r in missed], 'o', mfc='none',
                    color='#d62728', ms=11, mew=1.5, linestyle='none', label='flight completed with violations')
        ax.set_xlabel('gain threshold $\\Theta_{th}$ [dBm]')
        ax.set_ylabel('$R_{ave}$ [bits/s/Hz]')
        ax.set_title('Average rate vs sensing threshold (paper Fig. 9)')
        ax.legend(loc='best', frameon=True, framealpha=0.8)
        save(fig, path)


def check_mission_inputs(params: Optional[dict], source: str, schemes: Sequence[str] = (),
                         seeds: Sequence[int] = (), beam_modes: Sequence[Optional[str]] = ()) -> None:
    """Refuse, before any cell runs, a params override `isac mission` would refuse with the
    cells' options (--scheme, --seed, --beam-mode: a params file setting them otherwise is a
    conflict), parameter values the nodes would refuse, and flight-verdict bounds."""
    from isac_bringup.mission_params import (MissionError, _load_yaml, check_node_params, explicit_value,
                                             merge_params)
    from isac_bringup.paths import mission_params_path
    from isac_analysis.verdict import VerdictError, bounds_from_params
    try:
        merged = merge_params(_load_yaml(mission_params_path(), 'default params file'), params or {}, source)
        bounds_from_params(merged, f'params file {source}' if source else 'default params')
        for option, values, node, key in (('--scheme', schemes, 'planner', 'scheme'), ('--seed', seeds, 'plant', 'seed'),
                                          ('--beam-mode', beam_modes, 'isac_beamformer', 'beam_mode')):
            for v in values:
                explicit_value(option, v, params or {}, node, key)
        for scheme in schemes or [merged['planner']['ros__parameters']['scheme']]:
            merged['planner']['ros__parameters']['scheme'] = scheme
            check_node_params(merged)
    except (MissionError, VerdictError) as exc:
        raise InputError(str(exc))


def resolve_disturbance(spec: Optional[str]) -> Optional[dict]:
    if spec is None:
        return None
    from isac_bringup.disturbances import DisturbanceError, resolve
    try:
        return resolve(spec).to_dict()
    except DisturbanceError as exc:
        raise InputError(str(exc))


def main(argv: Optional[list[str]] = None) -> int:
    ap = ArgumentParser(prog='isac sweep', description=__doc__.split('\n\n')[0] + (
        '\nExit codes: 0 every cell flown (ok, or completed with violations: reported apart), 2 bad input '
        '(nothing started), 1 a cell or the cluster failed.'))
    ap.add_argument('--schemes', nargs='+', default=list(schemes.names()), choices=schemes.names(),
                    type=checked(schemes.check_name), help='schemes to run (plugins: isac_planner.schemes)')
    ap.add_argument('--theta-th-dbm', nargs='+', type=float, default=list(DEFAULT_THRESHOLDS_DBM),
                    help='gain thresholds Theta_th to sweep [dBm]')
    ap.add_argument('--scenario', default='paper', help='shipped name (paper, quick) or scenario YAML')
    ap.add_argument('--params', default=None,
                    help='ROS params YAML passed to every mission (default: none, the scheme defaults)')
    ap.add_argument('--beam-mode', choices=('planned', 'online'), default=None,
                    help='beams in force in flight (default: planned, as in the paper)')
    ap.add_argument('--disturbance', default=None, metavar='NAME|FILE',
                    help='disturbance profile of every mission (config/disturbances.yaml); default none')
    ap.add_argument('--seed', type=int, default=0, help='seed of the plant disturbances (0..2^63-1)')
    ap.add_argument('--out', default='out/sweep', help='output directory (cells/, sweep.csv, sweep.json, sweep.png)')
    add_cluster_args(ap)
    args = ap.parse_args(argv)
    try:
        if not all(math.isfinite(t) for t in args.theta_th_dbm):
            raise InputError('--theta-th-dbm must be finite numbers')
        scenario, params = load_inputs(args)
        check_mission_inputs(params, args.params or '', schemes=args.schemes, seeds=[args.seed],
                             beam_modes=[args.beam_mode] if args.beam_mode else [])
        disturbance = resolve_disturbance(args.disturbance)
    except InputError as exc:
        print(f'isac sweep: error: {exc}', file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    say = lambda text: print(f'[sweep] {text}', flush=True)   # noqa: E731
    commit = client_commit(say)
    configs = [CellConfig(name=cell_name(s, t), scheme=s, scenario=scenario, theta_th_dbm=t, beam_mode=args.beam_mode,
                          params=params, disturbance=disturbance, seed=args.seed, commit=commit, fly_infeasible=args.fly_infeasible,
                          timeout_s=args.timeout,
                          labels={'scheme': s, 'theta_th_dbm': t, 'seed': args.seed,
                                  'disturbance': disturbance['name'] if disturbance else None})
               for s in args.schemes for t in args.theta_th_dbm]
    say(f'{len(configs)} cells ({", ".join(args.schemes)} x {args.theta_th_dbm} dBm)')
    runner = CellRunner('sweep', out, scheduler=args.scheduler, jobs=args.jobs, say=say)
    try:
        results = runner.run(configs, on_row=lambda r: _report(table_row(r)))
    except InputError as exc:   # the scheduler or a worker cannot run the project: nothing submitted
        print(f'isac sweep: error: {exc}', file=sys.stderr)
        return 2
    except OSError as exc:   # scheduler unreachable, output not writable
        print(f'isac sweep: error: {exc}', file=sys.stderr)
        return 1
    rows = [table_row(r) for r in results]
    write_csv(out / 'sweep.csv', rows, FIELDS)
    (out / 'sweep.json').write_text(json.dumps(rows, indent=2))
    plot(rows, out / 'sweep.png')
    return report_written(say, [out / 'sweep.csv', out / 'sweep.json', out / 'sweep.png'], rows)


if __name__ == '__main__':
    sys.exit(main())
