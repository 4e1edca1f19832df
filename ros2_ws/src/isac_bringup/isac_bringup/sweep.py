"""`isac sweep`: average rate vs the gain threshold Theta_th for each scheme (paper Fig. 9),
planned and actual, each cell a whole `isac mission` in its own process and ROS domain.

Resumable: a cell whose directory holds metrics.json is not recomputed; a failed cell
(FAILED marker) is retried. Writes OUT/sweep.csv, OUT/sweep.json and OUT/sweep.png.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any, Optional

from isac_bringup.domains import reserve_domain

DEFAULT_THRESHOLDS_DBM = (-40.0, -30.0, -20.0, -15.0, -10.0)


def cell_name(scheme: str, theta_dbm: float) -> str:
    return f'{scheme}_{theta_dbm:+.1f}dBm'.replace('+', 'p').replace('-', 'm')


def run_cell(args: argparse.Namespace, scheme: str, theta: float, domain: int) -> dict[str, Any]:
    cell = Path(args.out) / 'cells' / cell_name(scheme, theta)
    metrics_file = cell / 'metrics.json'
    if metrics_file.exists():
        row = {'scheme': scheme, 'theta_th_dbm': theta, 'status': 'cached', 'dir': str(cell), 'wall_s': 0.0,
               **_rates(json.loads(metrics_file.read_text()))}
        _report(row)
        return row
    if cell.exists():
        shutil.rmtree(cell)   # a failed or interrupted cell: start it again
    cmd = [sys.executable, '-m', 'isac_bringup.cli', 'mission', '--scheme', scheme, '--scenario', args.scenario,
           '--theta-th-dbm', str(theta), '--out', str(cell), '--seed', str(args.seed)]
    if args.params:
        cmd += ['--params', args.params]
    if args.beam_mode:
        cmd += ['--beam-mode', args.beam_mode]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    t0 = time.monotonic()
    cell.parent.mkdir(parents=True, exist_ok=True)
    log = cell.parent / f'{cell.name}.log'
    with open(log, 'w') as fh:
        code = subprocess.call(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
    row = {'scheme': scheme, 'theta_th_dbm': theta, 'dir': str(cell), 'wall_s': round(time.monotonic() - t0, 1)}
    if code == 0 and metrics_file.exists():
        row.update(status='ok', **_rates(json.loads(metrics_file.read_text())))
    else:
        reason = (cell / 'FAILED').read_text().strip().splitlines()[0] if (cell / 'FAILED').exists() else ''
        if not reason:
            lines = [l for l in log.read_text().splitlines() if l.strip()]
            reason = lines[-1] if lines else f'exit {code}'
        row.update(status='failed', message=reason, planned_avg_rate=None, actual_avg_rate=None)
    _report(row)
    return row


def _report(row: dict) -> None:
    print(f'[sweep] {row["scheme"]} {row["theta_th_dbm"]:+.1f} dBm: {row["status"]} planned '
          f'{row.get("planned_avg_rate")} actual {row.get("actual_avg_rate")} ({row["wall_s"]} s)', flush=True)


def _rates(m: dict) -> dict:
    return {'planned_avg_rate': m.get('planned_avg_rate'), 'actual_avg_rate': m.get('actual_avg_rate'),
            'min_gain_margin_db': m.get('min_gain_margin_db'),
            'time_below_threshold_s': m.get('time_below_threshold_s'),
            'tracking_rms_error_m': m.get('tracking_rms_error_m')}


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(7, 4.5))
    colors = {'P0': 'tab:red', 'P1': 'tab:blue', 'P2': 'tab:green'}
    for scheme in sorted({r['scheme'] for r in rows}):
        rs = sorted((r for r in rows if r['scheme'] == scheme and r.get('planned_avg_rate') is not None),
                    key=lambda r: r['theta_th_dbm'])
        if not rs:
            continue
        th = [r['theta_th_dbm'] for r in rs]
        ax.plot(th, [r['planned_avg_rate'] for r in rs], '-o', color=colors.get(scheme), label=f'{scheme} planned')
        ax.plot(th, [r['actual_avg_rate'] for r in rs], '--s', color=colors.get(scheme), label=f'{scheme} actual')
    ax.set_xlabel('beam-pattern gain threshold $\\Theta^{th}$ [dBm]')
    ax.set_ylabel('average weighted sum rate [bits/s/Hz]')
    ax.set_title('Average rate vs sensing threshold (paper Fig. 9)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Optional[list[str]] = None) -> int:
    ap = argparse.ArgumentParser(prog='isac sweep', description=__doc__.split('\n\n')[0])
    ap.add_argument('--schemes', nargs='+', default=['P0', 'P1', 'P2'], choices=['P0', 'P1', 'P2'])
    ap.add_argument('--theta-th-dbm', nargs='+', type=float, default=list(DEFAULT_THRESHOLDS_DBM))
    ap.add_argument('--scenario', default='paper')
    ap.add_argument('--params', default=None, help='ROS params YAML passed to every mission')
    ap.add_argument('--beam-mode', choices=('planned', 'online'), default=None)
    ap.add_argument('--jobs', type=int, default=2, help='missions run in parallel (default 2)')
    ap.add_argument('--seed', type=int, default=0)
    ap.add_argument('--out', default='out/sweep')
    args = ap.parse_args(argv)
    if args.jobs < 1:
        print('isac sweep: --jobs must be >= 1', file=sys.stderr)
        return 2
    from isac_common.scenario import ScenarioError, load_scenario
    try:
        load_scenario(args.scenario)
    except (ScenarioError, OSError) as exc:
        print(f'isac sweep: {exc}', file=sys.stderr)
        return 2
    if args.params and not Path(args.params).is_file():
        print(f'isac sweep: params file {args.params} not found', file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cells = [(s, t) for s in args.schemes for t in args.theta_th_dbm]
    held: list[socket.socket] = []
    domains: list[int] = []
    for _ in range(min(args.jobs, len(cells))):
        d, s = reserve_domain(range(102, 232), domains)
        domains.append(d)
        held.append(s)
    print(f'[sweep] {len(cells)} cells ({", ".join(args.schemes)} x {args.theta_th_dbm} dBm), '
          f'{len(domains)} in parallel, ROS domains {domains}', flush=True)
    free = list(domains)

    def job(cell: tuple[str, float]) -> dict:
        d = free.pop()
        try:
            return run_cell(args, cell[0], cell[1], d)
        finally:
            free.append(d)

    try:
        with ThreadPoolExecutor(max_workers=len(domains)) as pool:
            rows = list(pool.map(job, cells))   # order-preserving
    finally:
        for s in held:
            s.close()
    fields = ['scheme', 'theta_th_dbm', 'status', 'planned_avg_rate', 'actual_avg_rate', 'min_gain_margin_db',
              'time_below_threshold_s', 'tracking_rms_error_m', 'wall_s', 'dir', 'message']
    with open(out / 'sweep.csv', 'w', newline='') as fh:
        w = csv.DictWriter(fh, fieldnames=fields, extrasaction='ignore')
        w.writeheader()
        w.writerows(rows)
    (out / 'sweep.json').write_text(json.dumps(rows, indent=2))
    plot(rows, out / 'sweep.png')
    failed = [r for r in rows if r['status'] == 'failed']
    print(f'[sweep] wrote {out / "sweep.csv"}, {out / "sweep.json"}, {out / "sweep.png"}; '
          f'{len(rows) - len(failed)} of {len(rows)} cells ok', flush=True)
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())
