"""`isac study` through a real Dask cluster: a `dask scheduler` and two `dask worker`
processes on 127.0.0.1, a four-cell Monte-Carlo study (P0, breeze, seeds 0..3, quick
scenario) through --scheduler; one worker is SIGKILLed while its mission runs. The study
completes, every cell's result is present exactly once (the killed cell's from the other
worker), the killed worker's whole mission tree (the mission and its node processes, each in a
session of its own) does not outlive it, and a rerun reuses every cell.

Every wait is bounded (a hung study fails with the study's output, it never hangs the suite):
each mission has --timeout MISSION_TIMEOUT_S, the study STUDY_DEADLINE_S."""
import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import psutil
import pytest

from graph import ROOT, isac_env
from helpers.cheap_cells import metrics, plant_params, write_cheap_params

# Whole-study tests (several missions, a Dask cluster): `make test-cluster`, not the front-door
# suite. This one is not cheap enough for it: after the SIGKILL the one remaining worker runs four
# whole missions back to back (~35 s CPU each, ~25 s of it on the mission's serial path), so
# > 90 s even on an idle 2-core machine; measured 310 s and 420 s wall (load 7-30), 160 s CPU.
pytestmark = pytest.mark.cluster

DASK = str(Path(sys.executable).parent / 'dask')
MISSION_TIMEOUT_S = 300       # one cheap mission: ~30 s idle, ~60 s on a loaded 2-core machine
STUDY_DEADLINE_S = 1200       # four cells + one rerun on two workers, with room for a loaded machine


def _wait(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = predicate()
        if v:
            return v
        time.sleep(0.2)
    raise AssertionError(f'timed out waiting for {what}')


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and two no-nanny workers (so that a SIGKILL removes a worker for good)."""
    env = dict(isac_env(), ISAC_SOURCE_COMMIT=f'test-{uuid.uuid4().hex[:8]}')
    sched_file = tmp_path / 'scheduler.json'
    logs = tmp_path / 'dask-logs'
    logs.mkdir()
    procs = [subprocess.Popen([DASK, 'scheduler', '--host', '127.0.0.1', '--port', '0', '--dashboard-address',
                               '127.0.0.1:0', '--scheduler-file', str(sched_file)],
                              stdout=open(logs / 'scheduler.log', 'w'), stderr=subprocess.STDOUT, env=env)]
    try:
        _wait(lambda: sched_file.is_file() and sched_file.stat().st_size > 0, 120, 'the scheduler file')
        address = json.loads(sched_file.read_text())['address']
        assert address.startswith('tcp://127.0.0.1:')
        for i in range(2):
            procs.append(subprocess.Popen(
                [DASK, 'worker', address, '--nthreads', '1', '--no-nanny', '--host', '127.0.0.1',
                 '--no-dashboard', '--name', f'w{i}', '--death-timeout', '120'],
                stdout=open(logs / f'worker{i}.log', 'w'), stderr=subprocess.STDOUT, env=env))
        from distributed import Client
        with Client(address, timeout='60s') as c:
            c.wait_for_workers(2, timeout=300)
            pids = c.run(os.getpid)
            workers = {w['name']: (a, pids[a]) for a, w in c.scheduler_info(n_workers=-1)['workers'].items()}
        yield address, env, workers
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in procs:
            try:
                p.wait(30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_study_through_a_scheduler_survives_a_killed_worker_and_resumes(tmp_path, dask_cluster):
    address, env, workers = dask_cluster
    assert len(workers) == 2
    params = write_cheap_params(tmp_path)
    out = tmp_path / 'study'
    cmd = [str(ROOT / 'isac'), 'study', '--scenario', 'quick', '--schemes', 'P0', '--beam-modes', 'planned',
           '--disturbance', 'breeze', '--seeds', '0', '1', '2', '3', '--params', str(params), '--fly-infeasible',
           '--out', str(out), '--timeout', str(MISSION_TIMEOUT_S),
           '--scheduler', address]
    study = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines: list[str] = []
    started = threading.Event()

    def pump():
        for line in study.stdout:
            lines.append(line.rstrip('\n'))
            if ': started on ' in line:
                started.set()
    reader = threading.Thread(target=pump, daemon=True)
    reader.start()
    t_start = time.monotonic()
    try:
        assert started.wait(300), 'no cell started within 300 s:\n' + '\n'.join(lines)
        first = next(ln for ln in lines if ': started on ' in ln)
        victim_cell = first.split('] ')[1].split(':')[0]
        victim_addr = first.split('started on ')[1].split(' ')[0]
        victim_pid = int(first.split('pid ')[1].split(',')[0])
        assert victim_addr in {a for a, _ in workers.values()}
        assert victim_pid in {p for _, p in workers.values()}
        # mid-cell: the worker's mission has its whole graph up (the six nodes, the planner last)
        worker = psutil.Process(victim_pid)

        def mission_tree():
            missions = [c for c in worker.children() if 'mission' in ' '.join(c.cmdline())]
            return missions + missions[0].children(recursive=True) if missions and len(missions[0].children()) >= 6 \
                else None
        tree = _wait(mission_tree, 300, 'the mission of the first cell with its six node processes')
        assert not any(ln.startswith((f'[study] {victim_cell}: ok', f'[study] {victim_cell}: violations'))
                       for ln in lines)
        os.kill(victim_pid, signal.SIGKILL)
        # nothing of the killed worker's mission outlives it: the mission notices its parent is gone
        # and stops its graph, the nodes (sessions of their own) do not outlive the mission
        gone, alive = psutil.wait_procs(tree, timeout=120)
        assert not alive, [' '.join(p.cmdline()[:3]) for p in alive if p.is_running()]
        left = STUDY_DEADLINE_S - (time.monotonic() - t_start)
        try:
            study.wait(timeout=max(left, 1))
        except subprocess.TimeoutExpired:
            raise AssertionError(f'the study did not finish within {STUDY_DEADLINE_S} s:\n'
                                 + '\n'.join(lines[-60:])) from None
    finally:
        if study.poll() is None:
            study.kill()
            study.wait()
    reader.join(10)
    log = '\n'.join(lines)
    assert study.returncode == 0, log[-5000:]

    # the killed cell ran again, on the other worker
    starts = [ln for ln in lines if ln.startswith(f'[study] {victim_cell}: started on ')]
    assert len(starts) == 2 and starts[1].split('started on ')[1].split(' ')[0] != victim_addr, starts
    assert f'its previous worker {victim_addr} was lost' in starts[1], starts
    rows = list(csv.DictReader(open(out / 'study.csv')))
    assert sorted(int(r['seed']) for r in rows) == [0, 1, 2, 3]
    # flown cells: bounds held (ok) or missed (violations: a result, not a failure), as their metrics say
    assert all(r['status'] == ('ok' if metrics(r['dir'])['verdict']['held'] else 'violations') for r in rows), rows
    assert len({r['key'] for r in rows}) == 4 and len({r['dir'] for r in rows}) == 4
    # every cell's result present once: four cell directories, nothing partial left behind
    assert sorted(p.name for p in (out / 'cells').iterdir()) == sorted(Path(r['dir']).name for r in rows)
    for r in rows:
        cell = Path(r['dir'])
        m = metrics(cell)
        assert float(r['actual_avg_rate']) == m['actual_avg_rate']
        assert float(r['time_below_threshold_s']) == m['time_below_threshold_s']
        assert float(r['final_position_error_m']) == m['final_position_error_m']
        assert float(r['tracking_max_error_m']) == m['tracking_max_error_m']
        plant = plant_params(cell)   # each cell flew its own seed with the breeze profile
        assert plant['seed'] == int(r['seed']) and plant['wind_force_n'] == [3.0, 2.0]
        info = json.loads((cell / 'cell.json').read_text())
        assert info['status'] == r['status'] and info['key'] == r['key']
        if cell.name == victim_cell:
            assert info['worker'] != victim_addr
        assert log.count(f'[study] {cell.name}: {r["status"]}') == 1
    # seeds matter: the four flights are not all the same
    assert len({float(r['actual_avg_rate']) for r in rows} | {float(r['tracking_max_error_m']) for r in rows}) > 1
    for fig in ('study_box.png', 'study_scatter.png'):
        assert (out / fig).stat().st_size > 1000
    summary = json.loads((out / 'study.json').read_text())['summary']
    violations = sum(r['status'] == 'violations' for r in rows)
    assert len(summary) == 1 and (summary[0]['ok'], summary[0]['violations']) == (4 - violations, violations)
    assert summary[0]['actual_avg_rate']['max'] == max(float(r['actual_avg_rate']) for r in rows)

    # a rerun reuses all cells
    r2 = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)
    assert r2.returncode == 0, r2.stdout + r2.stderr
    assert 'all 4 cells reused' in r2.stdout
    assert [r['status'] for r in csv.DictReader(open(out / 'study.csv'))] == ['cached'] * 4
