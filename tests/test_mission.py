"""The mission entry script end to end on the quick scenario (real processes, real bag): one
quick P2 mission shared by the tests that only read its outputs (bag contents, planned rate,
marker scenes, viewer layouts, beam map and animation); its failure handling (a killed plant;
an infeasible plan: test_mission_infeasible.py), and its refusal of bad input."""
import json
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from graph import ROOT, isac_env

from paper_formulas import paper_rates  # noqa: E402
from scene_check import check_mission_scenes, layout_topics  # noqa: E402
from mission_run import FAST, ISAC, fast_params, last_message, run_in_process, run_isac  # noqa: E402



@pytest.fixture(scope='module')
def quick_mission(tmp_path_factory):
    """One quick P2 mission (one outer iteration), planned, flown, recorded and analysed once:
    the tests below only read its outputs."""
    tmp = tmp_path_factory.mktemp('quick_mission')
    out = tmp / 'run'
    t0 = time.monotonic()
    r = run_isac('mission', '--scenario', 'quick', '--scheme', 'P2', '--params', fast_params(tmp),
                 '--out', str(out), '--domain', 'auto', '--plan-cache', str(tmp / 'plan-cache'),
                 '--figure-formats', 'png')   # PNG + the GIF are looked at here (PDF/SVG: test_figures)
    print(f'quick P2 mission wall time {time.monotonic() - t0:.1f} s, output {out}')
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    return out, r


def _plan_messages(bag):
    """(waypoint positions, per-slot beams w/G_d) of a bag's latched plan."""
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        msgs = {c.topic: reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages(
            connections=[c for c in reader.connections if c.topic in ('/isac/plan/waypoints', '/isac/plan/beamforming')])}
    wp = np.array([(p.x, p.y) for p in msgs['/isac/plan/waypoints'].position])
    beams = [(np.asarray(s.w_real), np.asarray(s.w_imag), np.asarray(s.gd_real), np.asarray(s.gd_imag))
             for s in msgs['/isac/plan/beamforming'].slots]
    return wp, beams


def test_a_second_mission_flies_the_cached_plan(quick_mission, tmp_path):
    """`--plan-cache`: the first mission planned and stored its plan; the same mission again reads it
    back (no Algorithm 1 run: its status says so) and publishes exactly the same plan."""
    out, r = quick_mission
    assert 'not cached: planning' in r.stdout
    cache = out.parent / 'plan-cache'
    assert len(list(cache.glob('*.plan.pickle'))) == 1
    again = tmp_path / 'again'
    r2 = run_isac('mission', '--scenario', 'quick', '--scheme', 'P2', '--params', str(out.parent / 'fast.yaml'),
                  '--out', str(again), '--domain', 'auto', '--plan-cache', str(cache), '--no-analysis')
    assert r2.returncode == 0, r2.stdout[-3000:] + r2.stderr[-3000:]
    # the mission saw the entry; the planner read it (its own log: a status published the instant the
    # planner starts can precede the mission's subscription, the latched plan cannot)
    assert 'cached plan' in r2.stdout
    assert 'read from the plan cache' in (again / 'logs' / 'planner.log').read_text()
    assert 'read from the plan cache' not in (out / 'logs' / 'planner.log').read_text()
    wp1, b1 = _plan_messages(out / 'bag')
    wp2, b2 = _plan_messages(again / 'bag')
    np.testing.assert_array_equal(wp1, wp2)
    assert len(b1) == len(b2) == 10
    for x, y in zip(b1, b2):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)
    # another input, another key: a different scheme is planned, not read
    bad = run_isac('mission', '--scenario', 'quick', '--plan-cache', str(out / 'metrics.json'), '--out',
                   str(tmp_path / 'never'))
    assert bad.returncode == 2 and 'not a directory' in bad.stderr and not (tmp_path / 'never').exists()


def test_quick_mission_end_to_end(quick_mission):
    out, r = quick_mission
    assert 'flight complete' in r.stdout and 'plan P2' in r.stdout
    # --domain auto: a free domain (not this test process's, which it holds), said on stdout
    import re
    domain = int(re.search(r'^\[mission\] ROS domain (\d+) ', r.stdout, re.M).group(1))
    assert domain != int(os.environ['ROS_DOMAIN_ID'])
    assert not (out / 'FAILED').exists()
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['scheme'] == 'P2' and metrics['scenario'] == 'quick'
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
        wp = last_message(reader, '/isac/plan/waypoints')
        sched = last_message(reader, '/isac/plan/beamforming')
        flight = last_message(reader, '/uav/flight_status')
    # the flight met its bounds (the shipped ones: 1 m, 1 % of T below threshold, 5 % saturated):
    # done, exit 0, every bound held, measured as the plant reported it
    verdict = metrics['verdict']
    horizon = metrics['horizon_s']
    assert verdict['held'] is True and verdict['status'] == 'done' and '[mission] done: ' in r.stdout
    assert {n: b['allowed'] for n, b in verdict['bounds'].items()} == pytest.approx(
        {'final_position_error': 1.0, 'time_below_threshold': 0.01 * horizon, 'rotor_saturation': 0.05 * horizon})
    assert all(b['held'] and b['measured'] <= b['allowed'] for b in verdict['bounds'].values()), verdict
    assert verdict['bounds']['final_position_error']['measured'] == flight.final_position_error_m
    assert verdict['bounds']['rotor_saturation']['measured'] == flight.saturation_time_s
    # The planned rate metric against its definition, recomputed here with the test's own (11):
    # the weighted sum rate at every planned waypoint with the beams of the slot in force there,
    # trapezoid-integrated over the waypoint grid, divided by T.
    from isac_common.scenario import load_scenario
    scn = load_scenario('quick')
    t = np.array(wp.t)
    pos = np.array([(p.x, p.y) for p in wp.position])
    starts = np.array([s.slot_start_s for s in sched.slots])
    slot = np.clip(np.searchsorted(starts, t + 1e-9, side='right') - 1, 0, len(starts) - 1)
    beams = [(np.array(s.w_real) + 1j * np.array(s.w_imag)).reshape(s.num_users, s.num_antennas) for s in sched.slots]
    gds = [(np.array(s.gd_real) + 1j * np.array(s.gd_imag)).reshape(s.num_antennas, s.num_antennas) for s in sched.slots]
    wsr = np.array([paper_rates(p, beams[n], gds[n], scn) @ scn.user_weights for p, n in zip(pos, slot)])
    expected = float(np.sum(0.5 * (wsr[1:] + wsr[:-1]) * np.diff(t)) / (t[-1] - t[0]))
    assert metrics['planned_avg_rate_method'] == 'along_plan'
    assert metrics['planned_avg_rate'] == pytest.approx(expected, rel=1e-9)
    assert t[-1] - t[0] == pytest.approx(scn.horizon_s)


def test_mission_bag_records_the_disturbance_estimate(quick_mission):
    """The planner's disturbance observer on the calm quick flight: /uav/disturbance_estimate is in
    the bag at every 10th odometry sample the planner took (it reads the newest sample, LATEST_QOS:
    on a loaded machine it skips some), stamped in order and current (the last within 2 s of the
    flight's end, T = 10 s), and -- no wind configured -- every estimate after the first second is
    below 0.5 N with a positive x, y variance, z not estimated (0, variance -1)."""
    from rosbags.highlevel import AnyReader
    out, _ = quick_mission
    with AnyReader([out / 'bag']) as reader:
        conns = [c for c in reader.connections if c.topic == '/uav/disturbance_estimate']
        assert conns and conns[0].msgtype == 'isac_msgs/msg/DisturbanceEstimate'
        msgs = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
    assert len(msgs) >= 5
    t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in msgs]) - 1.0   # plan time
    assert np.all(np.diff(t) > 0) and 0.0 <= t[0] and 8.0 <= t[-1] <= 10.0 + 1e-9
    assert [m.samples for m in msgs] == list(range(10, 10 * len(msgs) + 1, 10))
    late = [m for m, tt in zip(msgs, t) if tt >= 1.0]
    assert late and max(np.hypot(m.force.x, m.force.y) for m in late) < 0.5
    for m in msgs:
        c = np.array(m.force_covariance).reshape(3, 3)
        assert m.force.z == 0.0 and c[2, 2] == -1.0 and c[0, 0] > 0 and c[1, 1] > 0


def test_static_world_publishes_the_scenario_users_unchanged(quick_mission):
    """The default world (static, the paper's): the world node's truth is the scenario's users at
    every 10 Hz tick of the flight, still and present; their reports (2 Hz, 0.3 s late, 2 m noise)
    scatter around those positions."""
    from rosbags.highlevel import AnyReader
    from isac_common.scenario import load_scenario
    users = load_scenario('quick').users
    out, _ = quick_mission
    with AnyReader([out / 'bag']) as reader:
        def msgs(topic):
            conns = [c for c in reader.connections if c.topic == topic]
            return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]
        truth, reports = msgs('/isac/world/users'), msgs('/isac/users')
    assert len(truth) >= 100 and len(reports) >= 20
    for m in truth:
        assert np.array_equal([[q.x, q.y] for q in m.positions], users) and all(m.present)
        assert all(q.x == q.y == 0.0 for q in m.velocities)
    err = np.array([[r.position.x - users[r.user_id][0], r.position.y - users[r.user_id][1]]
                    for m in reports for r in m.reports])
    assert len(err) == 8 * len(reports)
    n = len(err)
    assert np.all(np.abs(err.mean(axis=0)) < 4 * 2.0 / np.sqrt(n))          # unbiased (4 sigma)
    assert np.all(np.abs(err.std(axis=0) - 2.0) < 4 * 2.0 / np.sqrt(2 * n))  # 2 m per axis (4 sigma)
    assert all(np.allclose(r.covariance, [4.0, 0.0, 0.0, 4.0]) for m in reports for r in m.reports)


def test_mission_bag_markers_follow_the_recorded_gains(quick_mission):
    """The bag's /isac/markers (decoded with mcap_ros2): one scene per slot at least, marker
    positions = the scenario, target colours = the recorded gains, the ground grid = eq. (12)
    recomputed from the recorded beams."""
    check_mission_scenes(quick_mission[0])


def test_foxglove_layout_and_rviz_config_name_bag_topics(quick_mission):
    mission, _ = quick_mission
    import yaml as _yaml
    meta = _yaml.safe_load((mission / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    in_bag = {t['topic_metadata']['name'] for t in meta['topics_with_message_count'] if t['message_count'] > 0}
    layout = json.loads((ROOT / 'docs' / 'foxglove' / 'isac-mission.json').read_text())
    named = layout_topics(layout, set())
    assert {'/isac/markers', '/uav/odometry', '/isac/plan/path', '/isac/planner/status',
            '/isac/sensing/beam_pattern_gain', '/isac/comm/rates'} <= named
    assert named <= in_bag, f'layout names topics the bag lacks: {sorted(named - in_bag)}'
    rviz = _yaml.safe_load((ROOT / 'docs' / 'rviz' / 'isac-mission.rviz').read_text())
    displays = rviz['Visualization Manager']['Displays']
    rviz_topics = {d['Topic']['Value'] for d in displays if isinstance(d.get('Topic'), dict)}
    assert {'/isac/markers', '/uav/odometry', '/isac/plan/path'} <= rviz_topics <= in_bag
    assert rviz['Visualization Manager']['Global Options']['Fixed Frame'] == 'map'


def test_mission_beam_map_and_animation(quick_mission):
    mission, _ = quick_mission
    from PIL import Image, ImageSequence
    scn = yaml.safe_load((mission / 'scenario.yaml').read_text())
    gif = Image.open(mission / 'figures' / 'flight.gif')
    frames = [np.asarray(f.convert('RGB'), dtype=int) for f in ImageSequence.Iterator(gif)]
    assert len(frames) >= scn['num_slots']
    diffs = [np.abs(a - b).sum() for a, b in zip(frames, frames[1:])]
    assert min(diffs) > 0, 'two consecutive frames are identical'
    png = np.asarray(Image.open(mission / 'figures' / 'beam_map.png').convert('RGB'), dtype=int)
    assert png.std() > 20 and len(np.unique(png.reshape(-1, 3), axis=0)) > 200   # not blank


def test_mission_bag_carries_its_provenance(quick_mission):
    """The MCAP metadata record and the attachments, read with the mcap library (indexed and
    linear), against what the mission wrote and what git says here; metrics.json names the commit."""
    import hashlib
    import numpy
    from bag_records import RECORD, bag_info, custom_record, git_diff_sha256, git_dirty, git_head, mcap_records
    mission, _ = quick_mission
    meta, atts = mcap_records(mission / 'bag')
    rec = meta[RECORD]
    assert rec == custom_record(mission / 'bag')     # the same map in metadata.yaml
    head = git_head()
    assert rec['flown_commit'] == head and rec['flown_dirty'] == str(git_dirty()).lower()
    assert rec['flown_diff_sha256'] == git_diff_sha256()
    assert rec['command_line'].startswith('isac mission ') and '--scenario quick' in rec['command_line']
    assert rec['scenario'] == 'quick' and rec['seed'] == '0'
    assert rec['world_profile'] == 'static' and rec['disturbance_profile'] == 'params'
    assert rec['version.numpy'] == numpy.__version__ and rec['ros_distro'] == 'kilted'
    for name in ('scenario.yaml', 'params.yaml', 'metrics.json'):
        assert atts[name] == (mission / name).read_bytes(), name
    assert rec['scenario_sha256'] == hashlib.sha256(atts['scenario.yaml']).hexdigest()
    assert rec['params_sha256'] == hashlib.sha256(atts['params.yaml']).hexdigest()
    # the rosbag2 metadata inside the MCAP and metadata.yaml agree (kilted, not 'rosbags')
    inner = yaml.safe_load(meta['rosbag2']['serialized_metadata'])
    assert inner == bag_info(mission / 'bag') and inner['ros_distro'] == 'kilted'
    prov = json.loads((mission / 'metrics.json').read_text())['provenance']
    assert prov['flown_commit'] == prov['analysed_commit'] == head
    assert prov['code_differs'] is False   # the tree that flew analysed it (dirty or not: same diff)
    assert not [w for w in json.loads((mission / 'metrics.json').read_text())['warnings'] if 'code that flew' in w]
    # PlannerStatus on sim time: the clock's start (1 s) while planning, never a wall time
    from scene_check import decode
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec
              for m in decode(mission / 'bag', ['/isac/planner/status'])['/isac/planner/status']]
    assert stamps and all(1.0 <= t <= 1.0 + 11.0 for t in stamps), stamps[:5]


def test_analysis_at_another_commit_names_both(quick_mission, tmp_path):
    """The bag flown at HEAD, analysed by code that says it is at HEAD~1 (ISAC_SOURCE_COMMIT, the
    product's override for a tree without .git): metrics.json names both, and the analysis says so."""
    import subprocess as sp
    from bag_records import git_head
    mission, _ = quick_mission
    other = sp.run(['git', '-C', str(ROOT), 'rev-parse', 'HEAD~1'], capture_output=True, text=True,
                   check=True).stdout.strip()
    env = dict(isac_env(), ISAC_SOURCE_COMMIT=other)
    r = sp.run([ISAC, 'analyze', str(mission / 'bag'), '--out', str(tmp_path), '--figure-formats', 'png'],
               capture_output=True, text=True,
               env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((tmp_path / 'metrics.json').read_text())
    prov = m['provenance']
    assert prov['flown_commit'] == git_head() and prov['analysed_commit'] == other
    assert prov['code_differs'] is True
    said = [w for w in m['warnings'] if 'differs from the code that flew' in w]
    assert said and git_head()[:12] in said[0] and other[:12] in said[0]
    assert 'differs from the code that flew' in r.stderr


def test_foxglove_layout_series_plot_on_the_bag(quick_mission, tmp_path):
    """Every plot series of docs/foxglove/isac-mission.json evaluated on the bag with the series' own
    timestamp rule: the sensing margin, every user rate and the speed give >= 100 points inside the
    bag's time range (header stamps would give none: sim time, decades before the log times); the
    shipped file is what `isac layout` writes."""
    from bag_records import bag_info
    from foxglove_paths import plot_series, series_points
    mission, _ = quick_mission
    layout = json.loads((ROOT / 'docs' / 'foxglove' / 'isac-mission.json').read_text())
    info = bag_info(mission / 'bag')
    t0 = info['starting_time']['nanoseconds_since_epoch']
    t1 = t0 + info['duration']['nanoseconds']
    (mcap,) = list((mission / 'bag').glob('*.mcap'))
    counts = {s['value']: series_points(mcap, s, t0, t1) for _p, _t, s in plot_series(layout)}
    wanted = (['/isac/sensing/beam_pattern_gain.min_margin_db', '/uav/odometry.twist.twist.linear.@norm']
              + [f'/isac/comm/rates.user_rates[{m}]' for m in range(8)])
    for path in wanted:
        assert counts.get(path, 0) >= 100, (path, counts.get(path))
    assert all(n >= 1 for n in counts.values()), counts
    as_header = dict(value='/isac/sensing/beam_pattern_gain.min_margin_db', timestampMethod='headerStamp')
    assert series_points(mcap, as_header, t0, t1) == 0
    r = run_isac('layout', str(tmp_path / 'layout.json'), timeout=120)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / 'layout.json').read_text() == (ROOT / 'docs' / 'foxglove' / 'isac-mission.json').read_text()


def test_killed_plant_fails_the_mission_and_keeps_the_bag(tmp_path, test_node, graph, shared_plan_cache):   # graph: cleanup
    out = tmp_path / 'killed'
    params = dict(FAST)
    params['plant'] = {'ros__parameters': {'real_time_factor': 1.0}}   # slow flight: time to kill it
    pf = tmp_path / 'slow.yaml'
    pf.write_text(yaml.safe_dump(params))
    # P0: the cheapest real plan (the scheme does not matter to a dying plant)
    proc = subprocess.Popen([ISAC, 'mission', '--scenario', 'quick', '--scheme', 'P0', '--params', str(pf),
                             '--out', str(out), '--plan-cache', str(shared_plan_cache)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=isac_env())
    # wait until the flight runs and odometry flows (the mission runs in this session's ROS
    # domain: the test node sees it), then kill the plant process
    from nav_msgs.msg import Odometry
    from isac_common.qos import STREAM_QOS
    odom = test_node.collect(Odometry, '/uav/odometry', STREAM_QOS)
    deadline = time.monotonic() + 900
    plant_pid = None
    while time.monotonic() < deadline and proc.poll() is None:
        log = out / 'logs' / 'plant.log'
        if log.exists() and 'flying scheme' in log.read_text():
            out_ps = subprocess.run(['pgrep', '-f', f'uav_dynamics_sim/plant.*{out}'], capture_output=True, text=True)
            pids = [int(p) for p in out_ps.stdout.split()]
            if pids:
                plant_pid = pids[0]
                for k in range(20):   # some odometry is out (and so on its way into the bag)
                    test_node.next(odom, 120.0, f'odometry sample {k}')
                os.kill(plant_pid, signal.SIGKILL)
                break
        time.sleep(0.2)
    assert plant_pid is not None, 'the flight never started'
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode != 0
    assert 'process plant died' in stderr
    assert (out / 'FAILED').exists() and not (out / 'metrics.json').exists()
    from bag_records import RECORD, mcap_records
    meta, atts = mcap_records(out / 'bag')   # the failed run's bag still says where it came from
    assert RECORD in meta and set(atts) == {'scenario.yaml', 'params.yaml'}
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag']) as reader:
        odo = [c for c in reader.connections if c.topic == '/uav/odometry']
        assert odo and sum(1 for _ in reader.messages(connections=odo)) > 10


@pytest.mark.parametrize('args,expect', [
    (['--scenario', 'nonexistent.yaml'], 'no such scenario file'),
    (['--scheme', 'P9'], '--scheme'),
    (['--theta-th-dbm', '40'], 'exceeds what any beam'),
    (['--domain', '233'], '--domain must be in 0..232'),
    (['--domain', 'free'], "--domain must be 'auto' or an integer"),
])
def test_bad_input_one_line(tmp_path, args, expect):
    out = tmp_path / 'bad'
    r = run_in_process(['mission', '--out', str(out), *args])
    assert r.returncode != 0
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and expect in lines[0], r.stderr
    assert 'Traceback' not in r.stderr
    assert not out.exists()


def bad_scenario(tmp_path, change):
    from isac_common.scenario import load_scenario
    d = load_scenario('quick').to_dict()
    d.update(change)
    p = tmp_path / 'scn.yaml'
    p.write_text(yaml.safe_dump(d))
    return str(p)


@pytest.mark.parametrize('change,expect', [({'p_max_w': -1.0}, 'p_max_w'), ({'users': []}, 'users')])
def test_bad_scenario_one_line(tmp_path, change, expect):
    out = tmp_path / 'bad'
    r = run_in_process(['mission', '--out', str(out), '--scenario', bad_scenario(tmp_path, change)])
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
    r = run_in_process(['mission', '--out', str(out), '--params', str(pf)])
    assert r.returncode != 0 and 'Traceback' not in r.stderr
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert len(lines) == 1 and expect in lines[0], r.stderr
    assert not out.exists()
