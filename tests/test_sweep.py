"""`isac sweep` on its embedded Dask LocalCluster: four cells (P0 on the quick scenario at four
thresholds, breeze disturbances, one seed) give the same table as running the same missions
directly with `isac mission` (what the sweep's former local runner did), the cells run in
distinct ROS domains, and a second run reuses every cell.

What is compared bit for bit (helpers/cheap_cells.py): the planner's results and the plant's
final error always (PLANNED), the metrics of the recorded flight (FLOWN) whenever both runs
recorded every sample (on a loaded machine a bag can end before the sensing monitor caught up).
"""
import pytest
import csv
import json
import os
import subprocess
import uuid
from concurrent.futures import ThreadPoolExecutor

from graph import ROOT, isac_env
from helpers.cheap_cells import FLOWN, PLANNED, complete_recording, metrics, plant_params, write_cheap_params

# Whole-study tests (several missions, a Dask cluster): `make test-cluster`, not the front-door
# suite (eight whole missions: 490 s wall measured at load 14-30).
pytestmark = pytest.mark.cluster

THETAS = ('-40', '-35', '-30', '-25')
SEED = '5'
# every wait bounded (a hung run fails with its output, it never hangs the suite)
MISSION_TIMEOUT_S = 300       # one cheap mission: ~30 s idle, ~60 s on a loaded 2-core machine
SWEEP_DEADLINE_S = 1200       # four cells on two workers while four direct missions run beside them


def _direct_mission(params, theta: str, out) -> int:
    """One cell as the former local runner ran it: `isac mission` in its own reserved domain."""
    from isac_bringup.domains import reserve_domain
    domain, sock = reserve_domain(range(102, 232))
    try:
        env = dict(isac_env(), ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
        cmd = [str(ROOT / 'isac'), 'mission', '--scheme', 'P0', '--scenario', 'quick', '--params', str(params),
               '--theta-th-dbm', theta, '--disturbance', 'breeze', '--seed', SEED, '--fly-infeasible', '--out', str(out),
               '--timeout', str(MISSION_TIMEOUT_S), '--no-figures']   # as the cells (cells.py)
        with open(str(out) + '.log', 'w') as fh:
            return subprocess.call(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env, timeout=MISSION_TIMEOUT_S + 120)
    finally:
        sock.close()


def test_sweep_on_the_embedded_cluster_matches_direct_missions_and_resumes(tmp_path):
    params = write_cheap_params(tmp_path)
    out = tmp_path / 'sweep'
    # the cell keys include the source commit; pinned so that commits made to this working tree
    # while the test runs do not invalidate the cells between the two runs
    env = dict(isac_env(), ISAC_SOURCE_COMMIT=f'test-{uuid.uuid4().hex[:8]}')
    cmd = [str(ROOT / 'isac'), 'sweep', '--scenario', 'quick', '--schemes', 'P0', '--theta-th-dbm', *THETAS,
           '--params', str(params), '--disturbance', 'breeze', '--seed', SEED, '--fly-infeasible', '--out', str(out),
           '--jobs', '2', '--timeout', str(MISSION_TIMEOUT_S)]
    sweep = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    # the reference: the same four missions run directly, two at a time, meanwhile
    with ThreadPoolExecutor(2) as pool:
        codes = list(pool.map(lambda t: _direct_mission(params, t, tmp_path / f'direct{t}'), THETAS))
    try:
        stdout, _ = sweep.communicate(timeout=SWEEP_DEADLINE_S)
    except subprocess.TimeoutExpired:
        sweep.kill()   # its embedded workers go with it, their missions with them (isac_bringup.lifeline)
        stdout, _ = sweep.communicate()
        raise AssertionError(f'the sweep did not finish within {SWEEP_DEADLINE_S} s:\n{stdout[-4000:]}') from None
    assert sweep.returncode == 0, stdout[-4000:]
    # 0 done, 3 flown but a flight bound missed (a result of the cell, not a failure)
    assert set(codes) <= {0, 3}, [open(str(tmp_path / f'direct{t}') + '.log').read()[-2000:] for t in THETAS]

    assert 'embedded LocalCluster (2 worker processes)' in stdout and 'dashboard http://127.0.0.1:' in stdout
    domains = stdout.split('ROS domains [')[1].split(']')[0].split(',')
    assert len(domains) == 2 and len(set(domains)) == 2   # each worker process in its own domain
    rows = list(csv.DictReader(open(out / 'sweep.csv')))
    assert [(r['scheme'], float(r['theta_th_dbm'])) for r in rows] == [('P0', float(t)) for t in THETAS]
    compared_flown = 0
    for r, theta, code in zip(rows, THETAS, codes):
        cell, ref = metrics(r['dir']), metrics(tmp_path / f'direct{theta}')
        # the same flight, the same verdict: a cell has violations exactly when its direct mission exits 3
        assert r['status'] == {0: 'ok', 3: 'violations'}[code], (theta, r, code)
        assert r['verdict'] == ('held' if code == 0 else 'violated') and cell['verdict'] == ref['verdict']
        for key in PLANNED:
            assert cell[key] == ref[key], (theta, key, cell[key], ref[key])
        if complete_recording(cell) and complete_recording(ref):
            compared_flown += 1
            for key in FLOWN:
                assert cell[key] == ref[key], (theta, key, cell[key], ref[key])
        assert cell['theta_th_dbm'] == float(theta)
        # the table holds the cell's own numbers
        assert float(r['planned_avg_rate']) == cell['planned_avg_rate']
        assert float(r['actual_avg_rate']) == cell['actual_avg_rate']
        # the disturbance profile and seed reached the plant of both runs
        for d in (r['dir'], tmp_path / f'direct{theta}'):
            plant = plant_params(d)
            assert plant['seed'] == int(SEED) and plant['wind_force_n'] == [3.0, 2.0] and plant['gust_std_n'] == 1.5
        info = json.loads(open(os.path.join(r['dir'], 'cell.json')).read())
        assert info['key'] == r['key'] and info['status'] == r['status'] and info['config']['seed'] == int(SEED)
    print(f'flown metrics compared bit for bit in {compared_flown} of {len(rows)} cells (the others: a bag '
          'ended early on this loaded machine)')
    assert (out / 'sweep.png').stat().st_size > 1000
    assert sorted(p.name for p in (out / 'cells').iterdir()) == sorted(r['dir'].split('/')[-1] for r in rows)

    # resumable: a second run recomputes nothing and starts no cluster
    before = {r['dir']: open(os.path.join(r['dir'], 'cell.json')).read() for r in rows}
    r2 = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)
    assert r2.returncode == 0 and r2.stdout.count(': cached') == 4, r2.stdout + r2.stderr
    assert 'no cluster needed' in r2.stdout and 'LocalCluster' not in r2.stdout
    assert all(x['status'] == 'cached' for x in json.loads((out / 'sweep.json').read_text()))
    assert {d: open(os.path.join(d, 'cell.json')).read() for d in before} == before
