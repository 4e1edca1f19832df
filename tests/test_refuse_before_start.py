"""Bad input is refused before anything starts: every `isac` command here exits 2 with one line
on stderr naming what is wrong (through the CLI's entry point in this process; one case of each
command also through the real `./isac`), and nothing was started (a mission's nodes write their logs
into OUT/logs, a sweep's or study's cells into OUT/cells: neither exists afterwards)."""
from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
import yaml

from graph import ISAC, ROOT
from mission_run import run_in_process


def run_real(args: list[str], cwd: Path, timeout: float = 120.0, env: dict | None = None) -> subprocess.CompletedProcess:
    """``./isac ARGS`` as a user types it (the wrapper, the bootstrap, a new interpreter)."""
    return subprocess.run([ISAC, *args], cwd=str(cwd), capture_output=True, text=True, timeout=timeout,
                          env=env or dict(os.environ, ISAC_BOOTSTRAP_QUIET='1'))


def run(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    """The command through ``isac_bringup.cli.main`` in this process (mission_run.run_in_process);
    test_the_wrapper_refuses_as_the_cli_does keeps one case of each command on the real ``./isac``."""
    return run_in_process(args, cwd)


def one_line(r: subprocess.CompletedProcess, prog: str, *words: str) -> str:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith(f'isac {prog}: error: '), r.stderr
    assert 'Traceback' not in r.stdout + r.stderr
    for w in words:
        assert w in lines[0], (w, lines[0])
    return lines[0]


def params_file(tmp_path: Path, body: dict) -> str:
    p = tmp_path / 'params.yaml'
    p.write_text(yaml.safe_dump(body))
    return str(p)


MISSION_CASES = {
    'negative seed': (['--seed', '-1'], ['--seed', '-1']),
    'negative timeout': (['--timeout', '-5'], ['--timeout', '-5']),
    'nan timeout': (['--timeout', 'nan'], ['--timeout']),
    'seed in the params file': ([], ['plant', 'seed', '-1']),
    'option and params file disagree': (['--seed', '3'], ['--seed 3', 'plant.seed: 11']),
    'scheme disagrees': (['--scheme', 'P1'], ['--scheme P1', 'planner.scheme']),
    'queue size': ([], ['isac_beamformer', 'max_queued_requests']),
    'planner iterations': ([], ['planner', 'max_outer_iterations']),
    'plant pacing': ([], ['plant', 'real_time_factor']),
    'plant physics rate': ([], ['plant', 'physics_rate_hz']),
    'bag storage': ([], ['recorder', 'storage', 'zip']),
    'figure format unknown': (['--figure-formats', 'png,jpg'], ['--figure-formats', "'jpg'"]),
    'figure formats without png': (['--figure-formats', 'pdf'], ['--figure-formats', 'lack png']),
    'figure formats empty': (['--figure-formats', ''], ['--figure-formats', 'empty']),
    'world unknown': (['--world', 'moon'], ['--world', "'moon'"]),
    'world unknown in the params file': ([], ['isac_world', "'moon'"]),
    'world option and params file disagree': (['--world', 'walk'], ['--world walk', 'isac_world.world']),
    'report noise': ([], ['isac_world', 'noise_m']),
    'truth rate': ([], ['isac_world', 'truth_rate_hz']),
    'oracle of the static world': (['--oracle'], ['--oracle', "'static'", 'nothing']),
    'oracle online': (['--oracle', '--world', 'walk', '--online', '--scheme', 'P1'], ['--oracle', '--online']),
    'oracle of churn': (['--oracle', '--world', 'churn'], ['--oracle', "'churn'", 'presence']),
    'tasks file missing': (['--tasks', '/no/such/tasks.yaml'], ['--tasks', '/no/such/tasks.yaml', 'no such']),
    'task timeout': ([], ['isac_world', 'task_service_timeout_s']),
}
PARAMS = {
    'seed in the params file': {'plant': {'ros__parameters': {'seed': -1}}},
    'option and params file disagree': {'plant': {'ros__parameters': {'seed': 11}}},
    'scheme disagrees': {'planner': {'ros__parameters': {'scheme': 'P2'}}},
    'queue size': {'isac_beamformer': {'ros__parameters': {'max_queued_requests': -4}}},
    'planner iterations': {'planner': {'ros__parameters': {'max_outer_iterations': 0}}},
    'plant pacing': {'plant': {'ros__parameters': {'real_time_factor': -1.0}}},
    'plant physics rate': {'plant': {'ros__parameters': {'physics_rate_hz': 0.0}}},
    'bag storage': {'recorder': {'ros__parameters': {'storage': 'zip'}}},
    'world unknown in the params file': {'isac_world': {'ros__parameters': {'world': 'moon'}}},
    'world option and params file disagree': {'isac_world': {'ros__parameters': {'world': 'drive'}}},
    'report noise': {'isac_world': {'ros__parameters': {'report_noise_m': -1.0}}},
    'truth rate': {'isac_world': {'ros__parameters': {'truth_rate_hz': 0.0}}},
    'task timeout': {'isac_world': {'ros__parameters': {'task_service_timeout_s': -1.0}}},
}


@pytest.mark.parametrize('command,args,words', [
    ('mission', ['--scenario', 'quick', '--seed', '-1'], ['--seed', '-1']),
    ('mission', ['--scenario', 'quick', '--params', 'PARAMS'], ['plant', 'seed', '-1']),
    ('analyze', ['MISSING'], ['MISSING']),
    ('compare', ['MISSING'], ['MISSING']),
    ('sweep', ['--scenario', 'quick', '--seed', '-1'], ['--seed']),
    ('study', ['--scenario', 'quick', '--num-seeds', '0'], ['--num-seeds']),
])
def test_the_wrapper_refuses_as_the_cli_does(tmp_path, command, args, words):
    """One case of each command through the real ``./isac`` (the others run cli.main in-process):
    the same one line, exit 2, nothing created."""
    fill = {'PARAMS': params_file(tmp_path, {'plant': {'ros__parameters': {'seed': -1}}}),
            'MISSING': str(tmp_path / 'missing')}
    args = [fill.get(a, a) for a in args]
    words = [fill.get(w, w) for w in words]
    out = tmp_path / 'out'
    real = run_real([command, *args, '--out', str(out)], tmp_path)
    one_line(real, command, *words)
    assert not out.exists()
    inproc = run([command, *args, '--out', str(out)], tmp_path)
    assert (inproc.returncode, inproc.stderr.strip()) == (real.returncode, real.stderr.strip())


@pytest.mark.parametrize('case', list(MISSION_CASES))
def test_mission_refuses_bad_input_before_starting_anything(tmp_path, case):
    args, words = MISSION_CASES[case]
    out = tmp_path / 'out'
    extra = ['--params', params_file(tmp_path, PARAMS[case])] if case in PARAMS else []
    r = run(['mission', '--scenario', 'quick', '--out', str(out), *args, *extra], tmp_path)
    one_line(r, 'mission', *words)
    assert not out.exists(), 'the mission created its output (its nodes log there)'


def test_mission_refuses_scenario_tracks_that_go_back_or_meet_a_moving_world(tmp_path):
    from isac_common.scenario import load_scenario
    d = load_scenario('quick').to_dict()
    d['user_tracks'] = [{'velocity': [1.0, 0.0]} for _ in range(8)]
    ok = tmp_path / 'tracks.yaml'
    ok.write_text(yaml.safe_dump(d))
    out = tmp_path / 'out'
    one_line(run(['mission', '--scenario', str(ok), '--world', 'walk', '--out', str(out)], tmp_path), 'mission',
             'user_tracks', "'walk'")
    d['user_tracks'] = [{'waypoints': [[0.0, 1.0, 2.0], [2.0, 1.0, 2.0], [1.0, 3.0, 3.0]]} for _ in range(8)]
    back = tmp_path / 'back.yaml'
    back.write_text(yaml.safe_dump(d))
    one_line(run(['mission', '--scenario', str(back), '--out', str(out)], tmp_path), 'mission',
             str(back), "'user_tracks[0]'", 'strictly increasing')
    assert not out.exists()


GOOD_TASK = {'task_id': 1, 'at_s': 2.0, 'center': [460.0, 525.0], 'size_x_m': 16.0, 'size_y_m': 8.0,
             'gain_threshold_dbm': -40.0, 'start_s': 3.0, 'end_s': 9.0}
BAD_TASKS = {   # file body -> words of the one line
    'not a list': ({'tasks': 3}, ["'tasks'", 'list']),
    'unknown field': ({'tasks': [{**GOOD_TASK, 'radius': 3.0}]}, ["'tasks[0]'", "'radius'"]),
    'missing at_s': ({'tasks': [{k: v for k, v in GOOD_TASK.items() if k != 'at_s'}]}, ["'tasks[0]'", "'at_s'"]),
    'negative at_s': ({'tasks': [{**GOOD_TASK, 'at_s': -1.0}]}, ["'tasks[0].at_s'", '>= 0']),
    'id 0': ({'tasks': [{**GOOD_TASK, 'task_id': 0}]}, ["'tasks[0].task_id'", "scenario's area"]),
    'repeated id': ({'tasks': [GOOD_TASK, {**GOOD_TASK, 'at_s': 4.0, 'center': [400.0, 500.0]}]},
                    ["'tasks[1].task_id'", 'repeats tasks[0]']),
    'rectangle and points': ({'tasks': [{**GOOD_TASK, 'points': [[1.0, 2.0]]}]}, ["'tasks[0]'", 'both']),
    'a point that is no point': ({'tasks': [{**{k: v for k, v in GOOD_TASK.items() if k not in
                                             ('center', 'size_x_m', 'size_y_m')}, 'points': [[1.0]]}]},
                                 ["'tasks[0].points[0]'", '[x, y]']),
    'nan threshold': ({'tasks': [{**GOOD_TASK, 'gain_threshold_dbm': float('nan')}]},
                      ["'tasks[0].gain_threshold_dbm'", 'finite']),
}


@pytest.mark.parametrize('case', list(BAD_TASKS))
def test_mission_refuses_a_bad_tasks_file_before_starting_anything(tmp_path, case):
    body, words = BAD_TASKS[case]
    f = tmp_path / 'tasks.yaml'
    f.write_text(yaml.safe_dump(body))
    out = tmp_path / 'out'
    one_line(run(['mission', '--scenario', 'quick', '--tasks', str(f), '--out', str(out)], tmp_path), 'mission',
             '--tasks', str(f), *words)
    assert not out.exists()


def test_mission_refuses_an_out_that_is_a_file(tmp_path):
    f = tmp_path / 'taken'
    f.write_text('mine\n')
    for out in (f, f / 'sub'):
        one_line(run(['mission', '--scenario', 'quick', '--out', str(out)], tmp_path), 'mission',
                 str(out), 'not a directory')
    assert f.read_text() == 'mine\n'


@pytest.mark.parametrize('command', ['analyze', 'compare'])
def test_analyze_and_compare_refuse_an_out_that_is_a_file_or_a_missing_run(tmp_path, command):
    f = tmp_path / 'taken'
    f.write_text('mine\n')
    one_line(run([command, str(tmp_path / 'missing'), '--out', str(tmp_path / 'o')], tmp_path), command,
             str(tmp_path / 'missing'))
    one_line(run([command, str(f), '--out', str(tmp_path / 'o')], tmp_path), command, str(f))
    one_line(run([command, str(tmp_path / 'missing'), '--out', str(f)], tmp_path), command, '--out', 'not a directory')
    assert f.read_text() == 'mine\n' and not (tmp_path / 'o').exists()


def test_analyze_refuses_bad_figure_formats_before_reading_the_bag(tmp_path):
    out = tmp_path / 'o'
    for formats, word in (('png,jpg', "'jpg'"), ('pdf', 'lack png'), ('', 'empty')):
        # the bag is missing too: the formats are refused first, by the option parser
        one_line(run(['analyze', str(tmp_path / 'missing'), '--out', str(out), '--figure-formats', formats],
                     tmp_path), 'analyze', '--figure-formats', word)
    assert not out.exists()


@pytest.mark.parametrize('command,args,words', [
    ('sweep', ['--seed', '-1'], ['--seed']),
    ('sweep', ['--timeout', 'inf'], ['--timeout']),
    ('study', ['--seeds', '2', '-3'], ['--seeds']),
    ('study', ['--num-seeds', '0'], ['--num-seeds']),
    ('study', ['--world', 'wlk'], ['--world', "'wlk'"]),
    ('study', ['--world', 'walk', 'walk'], ['--world', 'distinct']),
    ('study', ['--modes', 'frozen', 'frozen'], ['--modes', 'distinct']),
    ('study', ['--modes', 'frozen', 'oracle'], ['oracle', 'static']),
    ('study', ['--modes', 'oracle', '--world', 'churn'], ['oracle', 'churn']),
    ('study', ['--tasks', 'no-such-tasks.yaml'], ['--tasks']),
])
def test_sweep_and_study_refuse_bad_options_before_any_cell(tmp_path, command, args, words):
    out = tmp_path / 'out'
    one_line(run([command, '--scenario', 'quick', '--out', str(out), *args], tmp_path), command, *words)
    assert not out.exists()


def test_study_refuses_a_params_file_that_contradicts_its_seeds(tmp_path):
    out = tmp_path / 'out'
    p = params_file(tmp_path, {'plant': {'ros__parameters': {'seed': 11}}})
    one_line(run(['study', '--scenario', 'quick', '--seeds', '3', '--params', p, '--out', str(out)], tmp_path),
             'study', '--seed 3', 'plant.seed: 11')
    assert not out.exists()


def test_sweep_refuses_a_scheduler_that_cannot_import_the_project(tmp_path):
    # a scheduler started outside the workspace environment (the venv's dask, no sourced install)
    env = {'PATH': '/usr/bin:/bin', 'HOME': os.environ.get('HOME', '/tmp')}
    sched_file = tmp_path / 'scheduler.json'
    dask = ROOT / '.venv' / 'bin' / 'dask'
    with open(tmp_path / 'scheduler.log', 'w') as log:
        sched = subprocess.Popen([str(dask), 'scheduler', '--host', '127.0.0.1', '--port', '0',
                                  '--dashboard-address', '127.0.0.1:0', '--scheduler-file', str(sched_file)],
                                 stdout=log, stderr=subprocess.STDOUT, env=env, cwd=str(tmp_path))
    try:
        deadline = time.monotonic() + 120.0
        while not (sched_file.is_file() and sched_file.stat().st_size > 0):
            assert sched.poll() is None and time.monotonic() < deadline, (tmp_path / 'scheduler.log').read_text()
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())['address']
        out = tmp_path / 'out'
        # no worker joins this scheduler: without the check the sweep would wait for one for ever
        r = run_real(['sweep', '--scheduler', address, '--scenario', 'quick', '--schemes', 'P1', '--theta-th-dbm',
                      '-25', '--out', str(out)], tmp_path, timeout=300.0)
        one_line(r, 'sweep', address, "No module named 'isac_tools'", './isac exec dask scheduler')
        assert not list((out / 'cells').glob('*')), 'a cell was run'
    finally:
        sched.terminate()
        sched.wait(30)
