"""`isac sweep` on the quick scenario: two cells run as parallel missions in their own ROS
domains, the table and figure are written, and a second run reuses the finished cells."""
import csv
import json
import subprocess
import time

import yaml

from graph import ROOT, isac_env


def test_sweep_runs_cells_in_parallel_and_resumes(tmp_path):
    params = tmp_path / 'fast.yaml'
    params.write_text(yaml.safe_dump({'planner': {'ros__parameters': {'max_outer_iterations': 1}}}))
    out = tmp_path / 'sweep'
    cmd = [str(ROOT / 'isac'), 'sweep', '--scenario', 'quick', '--schemes', 'P0', '--theta-th-dbm', '-40', '-30',
           '--params', str(params), '--out', str(out), '--jobs', '2']
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=1500, env=isac_env())
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    rows = list(csv.DictReader(open(out / 'sweep.csv')))
    assert [(x['scheme'], float(x['theta_th_dbm'])) for x in rows] == [('P0', -40.0), ('P0', -30.0)]
    assert all(x['status'] == 'ok' for x in rows)
    domains = r.stdout.split('ROS domains [')[1].split(']')[0].split(',')
    assert len(domains) == 2 and len(set(domains)) == 2   # each parallel mission in its own domain
    for x in rows:
        m = json.loads(open(x['dir'] + '/metrics.json').read())
        assert m['theta_th_dbm'] == float(x['theta_th_dbm'])
        assert float(x['planned_avg_rate']) == m['planned_avg_rate']
    assert (out / 'sweep.png').stat().st_size > 1000
    # resumable: a second run recomputes nothing
    t0 = time.monotonic()
    r2 = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=isac_env())
    assert r2.returncode == 0 and r2.stdout.count(': cached') == 2, r2.stdout
    assert time.monotonic() - t0 < 60
    assert json.loads((out / 'sweep.json').read_text())[0]['status'] == 'cached'
