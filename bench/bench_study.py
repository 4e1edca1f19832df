#!/usr/bin/env python3
"""Benchmark of `isac study`'s Dask path: throughput (cells per minute) on the embedded
LocalCluster with 1 and with 2 worker processes, and the overhead per cell of the Dask path
over running the same mission directly.

Run from the repository root (inside the workspace environment):
    ./isac exec python bench/bench_study.py [--cells-per-worker K] [--json]

Cells are the tests' cheap cells (tests/helpers/cheap_cells.py: quick scenario, P0, one
Algorithm 1 iteration, breeze disturbances, one seed per cell), each a whole `isac mission`
(six node processes, bag, analysis). Measured in this one process, in this order:
1. K cells on a LocalCluster of 1 worker and, at the same time (so that both see the same
   load on a shared machine), one mission run directly (`python -m isac_bringup.cli mission`
   in a reserved ROS domain), the baseline;
2. then 2K cells on a LocalCluster of 2 workers (fresh output directories: nothing reused);
   walls from the client's start (cluster start-up included) to the last result written;
3. overhead per cell = (wall of the 1-worker run) / K - (direct mission wall), and the Dask
   bookkeeping alone = (1-worker wall - sum of the missions' own wall times on the worker) / K.
The machine's load average is printed: on a shared machine every number moves with it.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'tests'))

from helpers.cheap_cells import CHEAP_PARAMS  # noqa: E402
from isac_tools.cells import CellConfig, source_commit  # noqa: E402
from isac_tools.cluster import CellRunner  # noqa: E402
from isac_bringup.disturbances import resolve  # noqa: E402
from isac_bringup.domains import reserve_domain  # noqa: E402
from isac_common.scenario import load_scenario  # noqa: E402


def configs(seeds: list[int], commit: str) -> list[CellConfig]:
    scn = load_scenario('quick').to_dict()
    prof = resolve('breeze').to_dict()
    return [CellConfig(name=f'P0_planned_breeze_s{s:03d}', scheme='P0', scenario=scn, theta_th_dbm=None,
                       beam_mode='planned', params=CHEAP_PARAMS, disturbance=prof, seed=s, commit=commit, fly_infeasible=True,
                       labels={'seed': s}) for s in seeds]


def direct_mission(tmp: Path, seed: int) -> float:
    import yaml
    params = tmp / 'cheap.yaml'
    params.write_text(yaml.safe_dump(CHEAP_PARAMS))
    domain, sock = reserve_domain(range(102, 232))
    try:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        cmd = [sys.executable, '-m', 'isac_bringup.cli', 'mission', '--scheme', 'P0', '--scenario', 'quick',
               '--params', str(params), '--beam-mode', 'planned', '--disturbance', 'breeze', '--seed', str(seed),
               '--fly-infeasible', '--out', str(tmp / 'direct')]
        t0 = time.monotonic()
        with open(tmp / 'direct.log', 'w') as fh:
            code = subprocess.call(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env)
        wall = time.monotonic() - t0
    finally:
        sock.close()
    from isac_common.cliargs import FLIGHT_VIOLATIONS
    if code not in (0, FLIGHT_VIOLATIONS):   # 3: flown, a flight bound missed (a result, timed alike)
        raise SystemExit(f'bench_study: direct mission failed (exit {code}); see {tmp / "direct.log"}')
    return wall


def dask_run(tmp: Path, workers: int, seeds: list[int], commit: str) -> dict:
    out = tmp / f'dask{workers}'
    runner = CellRunner('bench', out, jobs=workers, say=lambda text: print(f'  [w={workers}] {text}', flush=True))
    t0 = time.monotonic()
    rows = runner.run(configs(seeds, commit))
    wall = time.monotonic() - t0
    bad = [r for r in rows if r['status'] == 'failed']
    if bad:
        raise SystemExit(f'bench_study: {len(bad)} cells failed: {bad[0]["message"]}')
    mission_walls = [json.loads((Path(r['dir']) / 'cell.json').read_text())['mission_wall_s'] for r in rows]
    return {'workers': workers, 'cells': len(rows), 'wall_s': wall, 'cells_per_min': 60.0 * len(rows) / wall,
            'mission_wall_s': mission_walls}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--cells-per-worker', type=int, default=2)
    ap.add_argument('--json', action='store_true')
    args = ap.parse_args()
    k = max(1, args.cells_per_worker)
    commit = source_commit()
    load0 = os.getloadavg()
    print(f'bench_study: {os.cpu_count()} cores, load average {load0[0]:.1f} / {load0[1]:.1f} / {load0[2]:.1f} '
          f'(1/5/15 min) at start', flush=True)
    with tempfile.TemporaryDirectory(prefix='bench-study-') as d:
        tmp = Path(d)
        # the baseline runs beside the 1-worker run: on a shared machine both then see the same load
        with ThreadPoolExecutor(1) as pool:
            fut = pool.submit(direct_mission, tmp, 0)
            one = dask_run(tmp, 1, list(range(1, 1 + k)), commit)
            direct = fut.result()
        print(f'direct mission: {direct:.1f} s', flush=True)
        two = dask_run(tmp, 2, list(range(1 + k, 1 + 3 * k)), commit)
    load1 = os.getloadavg()
    overhead = one['wall_s'] / one['cells'] - direct
    bookkeeping = (one['wall_s'] - sum(one['mission_wall_s'])) / one['cells']
    res = {'direct_mission_s': direct, 'one_worker': one, 'two_workers': two,
           'overhead_per_cell_s': overhead, 'overhead_per_cell_pct': 100.0 * overhead / direct,
           'dask_bookkeeping_per_cell_s': bookkeeping, 'speedup_2_vs_1': two['cells_per_min'] / one['cells_per_min'],
           'load_average_start': load0, 'load_average_end': load1}
    print(f'throughput, 1 worker : {one["cells_per_min"]:.3f} cells/min ({one["cells"]} cells in {one["wall_s"]:.1f} s;'
          f' missions on the worker {", ".join(f"{w:.1f}" for w in one["mission_wall_s"])} s)')
    print(f'throughput, 2 workers: {two["cells_per_min"]:.3f} cells/min ({two["cells"]} cells in {two["wall_s"]:.1f} s;'
          f' missions on the workers {", ".join(f"{w:.1f}" for w in two["mission_wall_s"])} s); '
          f'{res["speedup_2_vs_1"]:.2f}x the 1-worker throughput')
    print(f'overhead of the Dask path per cell (1 worker): {overhead:+.1f} s ({res["overhead_per_cell_pct"]:+.1f} % '
          f'of the direct mission, {direct:.1f} s); of which cluster start, task shipping, result transfer and '
          f'unpacking (wall minus the missions\' own time): {bookkeeping:.1f} s')
    print(f'load average at the end: {load1[0]:.1f} / {load1[1]:.1f} / {load1[2]:.1f}')
    if args.json:
        print(json.dumps(res, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
