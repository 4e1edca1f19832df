"""The smallest sweep and study (`make test-cluster`, ~200 s: over what the suite's 8-minute budget
leaves on 2 cores; the whole ones, several missions on a Dask cluster, are test_sweep.py /
test_study.py): `isac sweep` and `isac study`,
one cell each on their embedded Dask LocalCluster (one worker process), the same configuration
(P0, quick scenario, -30 dBm, breeze, seed 5, helpers/cheap_cells.py). Checked: each front door
ends 0 with its cell flown (ok, or violations when a flight bound was missed) and its table holding the cell's own numbers, the cell flew its seed and
profile, the two cells' planned results and plant error are equal bit for bit (one
configuration, two routes to the same mission), and a second sweep reuses its cell without a
cluster."""
import csv
import json
import subprocess
import uuid
from pathlib import Path

import pytest

from graph import ROOT, isac_env
from helpers.cheap_cells import PLANNED, metrics, plant_params, write_cheap_params

pytestmark = pytest.mark.cluster

MISSION_TIMEOUT_S = 300       # one cheap mission: ~30 s idle, ~60 s on a loaded 2-core machine
RUN_TIMEOUT_S = 900           # one cell and a LocalCluster, with room for a loaded machine
CELL = ['--scenario', 'quick', '--schemes', 'P0', '--disturbance', 'breeze', '--fly-infeasible',
        '--jobs', '1', '--timeout', str(MISSION_TIMEOUT_S)]


def _run(cmd: list[str], env: dict) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=RUN_TIMEOUT_S)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    return r


def test_one_cell_sweep_and_study_on_the_embedded_cluster(tmp_path):
    params = write_cheap_params(tmp_path)
    # cell keys include the source commit: pinned, so that commits made meanwhile change nothing
    env = dict(isac_env(), ISAC_SOURCE_COMMIT=f'test-{uuid.uuid4().hex[:8]}')
    isac = str(ROOT / 'isac')
    sweep_cmd = [isac, 'sweep', *CELL, '--theta-th-dbm', '-30', '--seed', '5', '--params', str(params),
                 '--out', str(tmp_path / 'sweep')]
    sweep = _run(sweep_cmd, env)
    assert 'embedded LocalCluster' in sweep.stdout, sweep.stdout
    study = _run([isac, 'study', *CELL, '--beam-modes', 'planned', '--theta-th-dbm', '-30', '--seeds', '5',
                  '--params', str(params), '--out', str(tmp_path / 'study')], env)

    (s_row,) = list(csv.DictReader(open(tmp_path / 'sweep' / 'sweep.csv')))
    (t_row,) = list(csv.DictReader(open(tmp_path / 'study' / 'study.csv')))
    for row in (s_row, t_row):
        cell = Path(row['dir'])
        m = metrics(cell)
        # flown: the bounds held (ok) or a bound missed (violations: a result, not a failure)
        assert row['status'] == ('ok' if m['verdict']['held'] else 'violations'), row
        assert float(row['actual_avg_rate']) == m['actual_avg_rate']
        assert m['scheme'] == 'P0' and m['theta_th_dbm'] == -30.0
        plant = plant_params(cell)                      # the seed and the breeze reached the plant
        assert plant['seed'] == 5 and plant['wind_force_n'] == [3.0, 2.0] and plant['gust_std_n'] == 1.5
        info = json.loads((cell / 'cell.json').read_text())
        assert info['status'] == row['status'] and info['key'] == row['key']
    assert float(s_row['planned_avg_rate']) == metrics(s_row['dir'])['planned_avg_rate']
    assert int(t_row['seed']) == 5
    # one configuration, two front doors: the same planned results and plant error, bit for bit
    a, b = metrics(s_row['dir']), metrics(t_row['dir'])
    assert {k: a[k] for k in PLANNED} == {k: b[k] for k in PLANNED}

    # resumable: the sweep again recomputes nothing and starts no cluster
    again = _run(sweep_cmd, env)
    assert again.stdout.count(': cached') == 1 and 'no cluster needed' in again.stdout, again.stdout
