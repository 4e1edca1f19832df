"""The mission entry script end to end on the quick scenario (real processes, real bag),
its failure handling (a killed plant), and its refusal of bad input."""
import json
import os
import signal
import subprocess
import time

import pytest
import yaml

from graph import ROOT, isac_env

ISAC = str(ROOT / 'isac')
FAST = {'planner': {'ros__parameters': {'max_outer_iterations': 1}}}


def run_isac(*args, timeout=900, **kw):
    return subprocess.run([ISAC, *args], capture_output=True, text=True, timeout=timeout, env=isac_env(), **kw)


def fast_params(tmp_path):
    p = tmp_path / 'fast.yaml'
    p.write_text(yaml.safe_dump(FAST))
    return str(p)


def test_quick_mission_end_to_end(tmp_path):
    out = tmp_path / 'run'
    t0 = time.monotonic()
    r = run_isac('mission', '--scenario', 'quick', '--scheme', 'P2', '--params', fast_params(tmp_path),
                 '--out', str(out))
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'flight complete' in r.stdout and 'plan P2' in r.stdout
    assert not (out / 'FAILED').exists()
    metrics = json.loads((out / 'metrics.json').read_text())
    text = json.dumps(metrics)
    assert 'P2' in text
    figures = list((out / 'figures').glob('*.png'))
    assert len(figures) >= 4 and all(f.stat().st_size > 1000 for f in figures)
    # the bag decodes with only its own definitions, and holds every mission topic
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag']) as reader:
        topics = {c.topic for c in reader.connections}
        for t in ('/isac/scenario', '/isac/plan/waypoints', '/isac/plan/control_profile', '/isac/plan/path',
                  '/isac/plan/beamforming', '/uav/odometry', '/uav/flight_status', '/isac/beamforming',
                  '/isac/sensing/beam_pattern_gain', '/isac/comm/rates', '/isac/planner/status', '/clock'):
            assert t in topics, t
        def count(topic):
            return sum(1 for _ in reader.messages(connections=[c for c in reader.connections if c.topic == topic]))
        # every 100 Hz sample of the 10 s flight (plus t = 0), and one gain/rate per sample: nothing lost
        assert count('/uav/odometry') == 1001
        assert count('/isac/sensing/beam_pattern_gain') == 1001 and count('/isac/comm/rates') == 1001
        assert count('/uav/control') == 1000 and count('/isac/beamforming') == 10
    print(f'quick P2 mission wall time {wall:.1f} s')


def test_killed_plant_fails_the_mission_and_keeps_the_bag(tmp_path):
    out = tmp_path / 'killed'
    params = dict(FAST)
    params['plant'] = {'ros__parameters': {'real_time_factor': 1.0}}   # slow flight: time to kill it
    pf = tmp_path / 'slow.yaml'
    pf.write_text(yaml.safe_dump(params))
    proc = subprocess.Popen([ISAC, 'mission', '--scenario', 'quick', '--scheme', 'P1', '--params', str(pf),
                             '--out', str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=isac_env())
    # wait until the flight runs, then kill the plant process
    deadline = time.monotonic() + 900
    plant_pid = None
    while time.monotonic() < deadline and proc.poll() is None:
        log = out / 'logs' / 'plant.log'
        if log.exists() and 'flying scheme' in log.read_text():
            out_ps = subprocess.run(['pgrep', '-f', f'uav_dynamics_sim/plant.*{out}'], capture_output=True, text=True)
            pids = [int(p) for p in out_ps.stdout.split()]
            if pids:
                plant_pid = pids[0]
                time.sleep(2.0)   # let some odometry be recorded
                os.kill(plant_pid, signal.SIGKILL)
                break
        time.sleep(0.2)
    assert plant_pid is not None, 'the flight never started'
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode != 0
    assert 'process plant died' in stderr
    assert (out / 'FAILED').exists() and not (out / 'metrics.json').exists()
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag']) as reader:
        odo = [c for c in reader.connections if c.topic == '/uav/odometry']
        assert odo and sum(1 for _ in reader.messages(connections=odo)) > 10


@pytest.mark.parametrize('args,expect', [
    (['--scenario', 'nonexistent.yaml'], 'no such scenario file'),
    (['--scheme', 'P9'], '--scheme'),
    (['--theta-th-dbm', '40'], 'exceeds what any beam'),
])
def test_bad_input_one_line(tmp_path, args, expect):
    out = tmp_path / 'bad'
    r = run_isac('mission', '--out', str(out), *args, timeout=120)
    assert r.returncode != 0
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and expect in lines[0], r.stderr
    assert 'Traceback' not in r.stderr
    assert not out.exists()


def bad_scenario(tmp_path, change):
    from isac_beamformer.scenario import load_scenario
    d = load_scenario('quick').to_dict()
    d.update(change)
    p = tmp_path / 'scn.yaml'
    p.write_text(yaml.safe_dump(d))
    return str(p)


@pytest.mark.parametrize('change,expect', [({'p_max_w': -1.0}, 'p_max_w'), ({'users': []}, 'users')])
def test_bad_scenario_one_line(tmp_path, change, expect):
    out = tmp_path / 'bad'
    r = run_isac('mission', '--out', str(out), '--scenario', bad_scenario(tmp_path, change), timeout=120)
    assert r.returncode != 0 and 'Traceback' not in r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and expect in lines[0], r.stderr
    assert not out.exists()


@pytest.mark.parametrize('params,expect', [
    ({'planner': {'ros__parameters': {'no_such_key': 1}}}, 'unknown parameter planner.no_such_key'),
    ({'plant': {'ros__parameters': {'real_time_factor': 'fast'}}}, 'plant.real_time_factor must be of type float'),
    ({'nobody': {'ros__parameters': {}}}, "unknown node 'nobody'"),
])
def test_bad_params_one_line(tmp_path, params, expect):
    pf = tmp_path / 'p.yaml'
    pf.write_text(yaml.safe_dump(params))
    out = tmp_path / 'bad'
    r = run_isac('mission', '--out', str(out), '--params', str(pf), timeout=120)
    assert r.returncode != 0 and 'Traceback' not in r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and expect in lines[0], r.stderr
    assert not out.exists()
