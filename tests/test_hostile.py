"""Hostile inputs and resource limits: files, service requests and messages that a careless or
hostile user of the graph can produce. Every one must end in one line (CLI: non-zero exit,
no traceback; service: an error response; node: one log line, the message dropped) and the
node must keep serving. A refused file costs nothing: the command runs under a 1 GiB
address-space limit and is refused before it starts anything (no output directory, not one line
on stdout); no wall or CPU time is asserted (the machine may be loaded)."""
from __future__ import annotations

import math
import os
import resource
import subprocess
import threading

import numpy as np
import pytest
import yaml
from geometry_msgs.msg import Point

from graph import ISAC, ROOT, latched_qos
from hostile_messages import hostile_beams, odometry as _odometry, slot_msg as _slot_msg  # noqa: F401

GIB = 1 << 30


def _quick() -> dict:
    from isac_common.scenario import load_scenario
    return load_scenario('quick').to_dict()


def hostile_files(tmp_path):
    files = {}
    rnd = np.random.default_rng(17).bytes(2048)
    (tmp_path / 'junk.yaml').write_bytes(b'\xcb' + rnd)
    files['random-bytes'] = (tmp_path / 'junk.yaml', 'not UTF-8')
    (tmp_path / 'empty.yaml').write_text('')
    files['empty'] = (tmp_path / 'empty.yaml', 'empty')
    (tmp_path / 'list.yaml').write_text(yaml.safe_dump([1, 2, 3]))
    files['list-shaped'] = (tmp_path / 'list.yaml', 'mapping')
    d = _quick()
    text = yaml.safe_dump(d).replace('altitude: 100.0', 'altitude: .nan')
    (tmp_path / 'nan.yaml').write_text(text)
    files['nan-valued'] = (tmp_path / 'nan.yaml', 'altitude')
    big = dict(d, num_antennas=100000)
    (tmp_path / 'big.yaml').write_text(yaml.safe_dump(big))
    files['huge-count'] = (tmp_path / 'big.yaml', 'max_antennas')
    slots = dict(d, num_slots=10**12)
    (tmp_path / 'slots.yaml').write_text(yaml.safe_dump(slots))
    files['huge-slots'] = (tmp_path / 'slots.yaml', 'max_slots')
    dup = yaml.safe_dump(d) + 'num_antennas: 12\n'
    (tmp_path / 'dup.yaml').write_text(dup)
    files['duplicate-key'] = (tmp_path / 'dup.yaml', 'duplicate key')
    return files


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (GIB, GIB))


def run_limited(args: list[str], cwd) -> subprocess.CompletedProcess:
    """Run under a 1 GiB address-space limit."""
    return subprocess.run([ISAC, *args], cwd=str(cwd), capture_output=True, text=True, timeout=300,
                          preexec_fn=_limit_memory, env=dict(os.environ, ISAC_BOOTSTRAP_QUIET='1'))


@pytest.mark.parametrize('command', ['mission', 'beamform'])
@pytest.mark.parametrize('kind', ['random-bytes', 'empty', 'list-shaped', 'nan-valued', 'huge-count',
                                  'huge-slots', 'duplicate-key'])
def test_hostile_scenario_file_one_line(tmp_path, command, kind):
    path, expect = hostile_files(tmp_path)[kind]
    out = tmp_path / 'out'
    args = (['mission', '--scenario', str(path), '--out', str(out)] if command == 'mission' else
            ['beamform', '--x', '450', '--y', '525', '--scenario', str(path)])
    r = run_limited(args, ROOT)
    assert r.returncode not in (0, None) and r.returncode > 0, (r.returncode, r.stderr)
    assert 'Traceback' not in r.stderr and 'Error:' not in r.stderr.replace('error:', '')
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith(f'isac {command}: error: ') and str(path) in lines[0] and expect in lines[0], lines
    assert r.stdout == '' and not out.exists(), r.stdout     # refused before anything started


def test_hostile_params_file_one_line(tmp_path):
    pf = tmp_path / 'params.yaml'
    pf.write_text('planner:\n  ros__parameters:\n    scheme: P1\n    scheme: P2\n')
    r = run_limited(['mission', '--scenario', 'quick', '--params', str(pf), '--out', str(tmp_path / 'o')], ROOT)
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    assert r.returncode != 0 and len(lines) == 1 and 'duplicate key' in lines[0] and str(pf) in lines[0], r.stderr


# -- the beamformer service ---------------------------------------------------------------
def start_beamformer(graph, **params):
    base = {'scenario': 'quick', 'workers': 2}
    base.update(params)
    return graph.run_node('beamformer', 'isac_beamformer', 'beamformer', node_name='isac_beamformer',
                          params=base, ready_services=['/isac_beamformer/solve'], timeout=60.0)


def request(positions, **fields):
    from isac_msgs.srv import SolveBeamforming
    req = SolveBeamforming.Request(positions=[Point(x=float(x), y=float(y), z=100.0) for x, y in positions])
    for k, v in fields.items():
        setattr(req, k, v)
    return req


def call(test_node, req, timeout=120.0):
    from isac_msgs.srv import SolveBeamforming
    return test_node.call(SolveBeamforming, '/isac_beamformer/solve', req, timeout=timeout)


def test_service_refuses_requests_over_the_limits(graph, test_node):
    from isac_beamformer.conversions import scenario_to_msg
    from isac_common.limits import DEFAULT_LIMITS
    from isac_common.scenario import load_scenario
    start_beamformer(graph)
    # 10,000 positions: refused before anything is solved (the limit and its parameter named)
    r = call(test_node, request([(450.0, 525.0)] * 10_000))
    assert not r.success and not r.slots
    assert 'max_positions_per_request' in r.message and str(DEFAULT_LIMITS.max_positions_per_request) in r.message
    # a 100,000-antenna scenario override: refused from its sizes, nothing allocated
    override = scenario_to_msg(load_scenario('quick'))
    override.num_antennas = 100_000
    r = call(test_node, request([(450.0, 525.0)], scenario=override))
    assert not r.success and 'max_antennas' in r.message and '100000' in r.message
    # an override with a NaN altitude and one with a list of 10^5 users
    bad = scenario_to_msg(load_scenario('quick'))
    bad.altitude = float('nan')
    r = call(test_node, request([(450.0, 525.0)], scenario=bad))
    assert not r.success and 'altitude' in r.message
    crowd = scenario_to_msg(load_scenario('quick'))
    crowd.users = [Point(x=1.0, y=2.0)] * 100_000
    r = call(test_node, request([(450.0, 525.0)], scenario=crowd))
    assert not r.success and 'max_users' in r.message
    # still serving: a well-formed request is solved
    r = call(test_node, request([(450.0, 525.0)]))
    assert r.success and len(r.slots) == 1 and r.slots[0].status == 'optimal', r.message


def test_second_client_answered_during_a_long_request_and_the_long_one_is_bounded(graph, test_node):
    from isac_msgs.srv import SolveBeamforming
    bf = start_beamformer(graph, max_request_s=40.0)
    # client A: the largest request the limits allow (600 slots: minutes of work)
    client_a = test_node.node.create_client(SolveBeamforming, '/isac_beamformer/solve')
    assert client_a.wait_for_service(timeout_sec=30.0)
    path = [(400.0 + i * 0.25, 525.0) for i in range(600)]
    future_a = client_a.call_async(request(path))
    done_a = threading.Event()
    future_a.add_done_callback(lambda _f: done_a.set())
    bf.wait_for_output('solving 600 positions', timeout=60.0)
    # client B, while A runs: answered with a solution
    r = call(test_node, request([(450.0, 525.0)]), timeout=120.0)
    assert r.success and r.slots[0].status == 'optimal', r.message
    assert not done_a.is_set(), 'the 600-slot request was over before the second client was served'
    # A is stopped at its limit (work bounded per request), with an error response naming it
    assert done_a.wait(180.0), 'the long request was not bounded by max_request_s'
    ra = future_a.result()
    assert not ra.success and 'max_request_s' in ra.message and not ra.slots, ra.message
    test_node.node.destroy_client(client_a)
    # and the node still serves
    r = call(test_node, request([(455.0, 525.0)]))
    assert r.success, r.message


def test_limits_are_declared_parameters(graph, test_node):
    from isac_common.limits import DEFAULT_LIMITS
    start_beamformer(graph, max_antennas=32)
    r = subprocess.run([ISAC, 'param', 'dump', '/isac_beamformer'], cwd=str(ROOT), capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    dumped = yaml.safe_load(r.stdout)
    params = next(iter(dumped.values()))['ros__parameters']
    assert params['max_antennas'] == 32
    for name in ('max_users', 'max_targets', 'max_slots', 'max_positions_per_request',
                 'max_rk4_steps_per_slot', 'max_horizon_s'):
        assert params[name] == getattr(DEFAULT_LIMITS, name)
    assert 'max_request_s' in params and 'max_concurrent_requests' in params


# -- hostile messages: one graph test per node ---------------------------------------------
def _until(condition, timeout: float, what: str, proc) -> None:
    """Wait for ``condition()`` (polled every 50 ms); fail with the process's output after ``timeout``."""
    import time
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f'no {what} within {timeout:.0f} s:\n{proc.tail(40)}'
        time.sleep(0.05)


def _once(proc, text):
    """The node logged ``text`` exactly once."""
    return proc.output().count(text) == 1


def test_beamformer_survives_hostile_messages(graph, test_node):
    from isac_common.scenario import load_scenario
    from isac_msgs.msg import BeamformingSchedule, SlotBeamforming
    from nav_msgs.msg import Odometry
    scn = load_scenario('quick')
    bf = start_beamformer(graph, beam_mode='planned')
    plan_pub = test_node.publisher(BeamformingSchedule, '/isac/plan/beamforming', latched_qos())
    odom_pub = test_node.publisher(Odometry, '/uav/odometry', 100)
    test_node.wait_for_subscribers('/isac/plan/beamforming', 1)
    test_node.wait_for_subscribers('/uav/odometry', 1)
    good = [_slot_msg(scn, i) for i in range(scn.num_slots)]
    # inconsistent slot count, a NaN slot, wrong lengths, slots out of order
    for slots in (good[:3], good[:-1] + [hostile_beams(scn)[0]], good[:-1] + [hostile_beams(scn)[1]],
                  list(reversed(good))):
        plan_pub.publish(BeamformingSchedule(scheme='P2', slots=slots))
    for _ in range(5):
        odom_pub.publish(_odometry(0.0, float('nan'), 525.0))
    odom_pub.publish(_odometry(0.0, 450.0, 525.0, nanosec=2_000_000_000))
    # user reports (issue 26): a user beyond M, a NaN position, a covariance that is no covariance
    from geometry_msgs.msg import Point
    from isac_msgs.msg import UserReport, UserReports
    rep_pub = test_node.publisher(UserReports, '/isac/users', 100)
    test_node.wait_for_subscribers('/isac/users', 1)
    for r in (UserReport(user_id=scn.num_users, present=True, covariance=[1.0, 0.0, 0.0, 1.0]),
              UserReport(user_id=0, present=True, position=Point(x=float('nan')), covariance=[1.0, 0.0, 0.0, 1.0]),
              UserReport(user_id=0, present=True, covariance=[1.0, 5.0, 5.0, 1.0])):
        rep_pub.publish(UserReports(reports=[r]))
    bf.wait_for_output('dropped a message on /isac/users', timeout=30.0)
    bf.wait_for_output('dropped a message on /uav/odometry', timeout=30.0)
    bf.wait_for_output('dropped a message on /isac/plan/beamforming', timeout=30.0)
    # still answers its service, then takes a good plan and publishes the beams in force
    r = call(test_node, request([(450.0, 525.0)]))
    assert r.success, r.message
    in_force = test_node.collect(SlotBeamforming, '/isac/beamforming', qos=100)
    plan_pub.publish(BeamformingSchedule(scheme='P2', slots=good))
    bf.wait_for_output('beamforming plan received', timeout=30.0)
    odom_pub.publish(_odometry(0.0, 450.0, 525.0))
    got = test_node.next(in_force, 30.0, 'beams in force')
    assert got.slot == 0 and list(got.w_real) == list(good[0].w_real)
    assert _once(bf, 'dropped a message on /uav/odometry') and _once(bf, 'dropped a message on /isac/plan/beamforming')
    assert _once(bf, 'dropped a message on /isac/users') and 'user reports received' not in bf.output()
    assert 'Traceback' not in bf.output()
    test_node.node.destroy_publisher(plan_pub)
    test_node.node.destroy_publisher(rep_pub)
    test_node.node.destroy_publisher(odom_pub)


def test_sensing_monitor_survives_hostile_messages(graph, test_node):
    from isac_common.scenario import load_scenario
    from isac_msgs.msg import BeamPatternGain, SlotBeamforming
    from nav_msgs.msg import Odometry
    scn = load_scenario('quick')
    mon = graph.run_node('monitor', 'isac_beamformer', 'sensing_monitor', node_name='sensing_monitor',
                         params={'scenario': 'quick'}, ready_nodes=['sensing_monitor'],
                         ready_topics=['/isac/sensing/beam_pattern_gain'], timeout=60.0)
    beams_pub = test_node.publisher(SlotBeamforming, '/isac/beamforming', 100)
    odom_pub = test_node.publisher(Odometry, '/uav/odometry', 100)
    test_node.wait_for_subscribers('/isac/beamforming', 1)
    test_node.wait_for_subscribers('/uav/odometry', 1)
    gains = test_node.collect(BeamPatternGain, '/isac/sensing/beam_pattern_gain', qos=100)
    for msg in hostile_beams(scn):
        beams_pub.publish(msg)
    odom_pub.publish(_odometry(0.0, float('inf'), 525.0))
    odom_pub.publish(_odometry(0.0, 450.0, 525.0, nanosec=4_000_000_000))
    # ground truth (issue 26): the same user twice, a user beyond M, lists of different lengths
    from geometry_msgs.msg import Point, Vector3
    from isac_msgs.msg import UserPositions
    truth_pub = test_node.publisher(UserPositions, '/isac/world/users', 100)
    test_node.wait_for_subscribers('/isac/world/users', 1)
    for ids, n in (([0, 0], 2), ([scn.num_users], 1), ([0, 1], 1)):
        truth_pub.publish(UserPositions(user_ids=ids, present=[True] * len(ids), positions=[Point()] * n,
                                        velocities=[Vector3()] * n))
    mon.wait_for_output('dropped a message on /isac/world/users', timeout=30.0)
    mon.wait_for_output('dropped a message on /isac/beamforming', timeout=30.0)
    mon.wait_for_output('dropped a message on /uav/odometry', timeout=30.0)
    # still serving: good beams and a good sample give a gain computed with those beams
    good = _slot_msg(scn, 0)
    beams_pub.publish(good)
    odom_pub.publish(_odometry(0.0, 450.0, 525.0))
    g = test_node.next(gains, 30.0, 'beam-pattern gain')
    from paper_formulas import beams_gains       # (12) written out in the tests, not the product's
    w = (np.array(good.w_real) + 1j * np.array(good.w_imag)).reshape(scn.num_users, scn.num_antennas)
    gd = (np.array(good.gd_real) + 1j * np.array(good.gd_imag)).reshape(scn.num_antennas, scn.num_antennas)
    expect = beams_gains(np.array([450.0, 525.0]), w, gd, scn)
    np.testing.assert_allclose(g.gains_w, expect, rtol=1e-12)
    assert _once(mon, 'dropped a message on /isac/beamforming') and _once(mon, 'dropped a message on /uav/odometry')
    assert _once(mon, 'dropped a message on /isac/world/users') and 'ground truth' not in mon.output()
    assert 'Traceback' not in mon.output()
    test_node.node.destroy_publisher(beams_pub)
    test_node.node.destroy_publisher(truth_pub)
    test_node.node.destroy_publisher(odom_pub)


def _get_parameter(test_node, node: str, name: str):
    from rcl_interfaces.srv import GetParameters
    r = test_node.call(GetParameters, f'/{node}/get_parameters', GetParameters.Request(names=[name]), timeout=30.0)
    return r.values[0]


def test_plant_survives_hostile_messages(graph, test_node):
    from geometry_msgs.msg import Vector3
    from isac_msgs.msg import ControlProfile, FlightStatus, SlotBeamforming, Waypoints
    from isac_common.scenario import load_scenario
    scn = load_scenario('quick')
    plant = graph.run_node('plant', 'uav_dynamics_sim', 'plant', node_name='plant',
                           params={'scenario': 'quick'}, ready_topics=['/uav/flight_status'], timeout=60.0)
    wp_pub = test_node.publisher(Waypoints, '/isac/plan/waypoints', latched_qos())
    prof_pub = test_node.publisher(ControlProfile, '/isac/plan/control_profile', latched_qos())
    beams_pub = test_node.publisher(SlotBeamforming, '/isac/beamforming', 100)
    test_node.wait_for_subscribers('/isac/plan/waypoints', 1)
    test_node.wait_for_subscribers('/isac/plan/control_profile', 1)
    # volatile beams: matched with the plant's subscription itself before they are sent
    test_node.wait_for_subscribers('/isac/beamforming', 1, timeout=60.0)
    statuses = test_node.collect(FlightStatus, '/uav/flight_status', qos=latched_qos())
    prof_pub.publish(ControlProfile(model='warp-drive', slot_times=[0.0, 1.0], values=[1.0, 2.0]))
    t = [0.0, 0.5, 1.0]
    pts = [Point(x=450.0, y=525.0, z=100.0)] * 3
    for bad in (Waypoints(t=t, position=pts[:2]),                                            # wrong lengths
                Waypoints(t=[0.0, float('nan'), 1.0], position=pts),                         # NaN time
                Waypoints(t=t, position=[Point(x=float('nan'), y=0.0, z=0.0)] * 3),          # NaN position
                Waypoints(t=[0.0, 1.0, 0.5], position=pts),                                  # not increasing
                Waypoints(t=t, position=pts, velocity=[Vector3()] * 2)):                     # wrong lengths
        wp_pub.publish(bad)
    for msg in hostile_beams(scn):
        beams_pub.publish(msg)
    # the hostile plan refused (waypoints and profile: latched, a depth-1 reader may keep the last
    # waypoints only), the beams dropped
    _until(lambda: 'rejected plan: ' in plant.output() and 'rejected control profile' in plant.output(),
           30.0, 'the waypoints and the profile refused', plant)
    plant.wait_for_output('dropped a message on /isac/beamforming', timeout=30.0)   # lock-step not fooled
    # still answers (its parameter service) and still waits for a plan: nothing was flown (the
    # latched status now, read by a new subscriber, and every status so far)
    value = _get_parameter(test_node, 'plant', 'real_time_factor')
    assert value.type == 3  # double
    now = test_node.wait_for_message(FlightStatus, '/uav/flight_status', timeout=30.0, qos=latched_qos())
    assert now.state == 'waiting', now
    seen = []
    while not statuses.empty():
        seen.append(statuses.get())
    assert seen and all(m.state == 'waiting' for m in seen), [m.state for m in seen]
    assert _once(plant, 'dropped a message on /isac/beamforming')
    assert 'Traceback' not in plant.output()
    for pub in (wp_pub, prof_pub, beams_pub):
        test_node.node.destroy_publisher(pub)


def test_recorder_drops_undecodable_bytes_and_keeps_the_bag_readable(graph, test_node, tmp_path):
    from isac_msgs.msg import PlannerStatus
    from rclpy.serialization import serialize_message
    bag = tmp_path / 'bag'
    rec = graph.run_node('recorder', 'isac_bringup', 'recorder', node_name='recorder',
                         params={'output': str(bag), 'topics': ['/isac/planner/status', '/uav/odometry'],
                                 'include_regex': ''},
                         ready_nodes=['recorder'], timeout=60.0)
    rec.wait_for_output('recorder ready', timeout=30.0)
    pub = test_node.publisher(PlannerStatus, '/isac/planner/status', 50)
    test_node.wait_for_subscribers('/isac/planner/status', 1)
    rng = np.random.default_rng(3)
    for _ in range(3):
        pub.publish(rng.bytes(200))                     # garbage bytes typed as PlannerStatus
    good = PlannerStatus(scheme='P2', phase='done', message='after the garbage')
    pub.publish(serialize_message(good))
    from nav_msgs.msg import Odometry
    odom = test_node.publisher(Odometry, '/uav/odometry', 50)
    test_node.wait_for_subscribers('/uav/odometry', 1)
    odom.publish(_odometry(0.0, float('nan'), 525.0))   # deserializes, but fails its validator
    odom.publish(_odometry(0.5, 451.0, 525.0))
    rec.wait_for_output('first message on /isac/planner/status', timeout=30.0)
    rec.wait_for_output('dropped a message on /isac/planner/status', timeout=30.0)
    rec.wait_for_output('first message on /uav/odometry', timeout=30.0)
    rec.wait_for_output('dropped a message on /uav/odometry', timeout=30.0)
    test_node.node.destroy_publisher(odom)
    assert _get_parameter(test_node, 'recorder', 'max_message_bytes').integer_value > 0   # still answers
    test_node.node.destroy_publisher(pub)
    assert rec.stop() == 0
    assert _once(rec, 'dropped a message on /isac/planner/status')
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        msgs = {c.topic: [] for c in reader.connections}
        for c, _, raw in reader.messages():
            msgs[c.topic].append(reader.deserialize(raw, c.msgtype))
    assert [m.message for m in msgs['/isac/planner/status']] == ['after the garbage']
    assert [m.pose.pose.position.x for m in msgs['/uav/odometry']] == [451.0]


def test_planner_survives_a_hostile_beamformer_answer(graph, test_node):
    from isac_msgs.msg import PlannerStatus
    from isac_msgs.srv import SolveBeamforming
    from isac_common.scenario import load_scenario
    from std_srvs.srv import Trigger
    scn = load_scenario('quick')
    answers = []

    def hostile(req, resp):
        # one slot per slot asked for, NaN beams: what a broken or hostile beamformer could send
        n_slots = len(req.positions) // max(1, req.positions_per_slot)
        resp.slots = [_slot_msg(scn, i, w_real=[float('nan')] * (scn.num_users * scn.num_antennas))
                      for i in range(n_slots)]
        resp.success = True
        answers.append(len(req.positions))
        return resp

    srv = test_node.node.create_service(SolveBeamforming, '/isac_beamformer/solve', hostile)
    statuses = test_node.collect(PlannerStatus, '/isac/planner/status', qos=100)
    try:
        planner = graph.run_node('planner', 'isac_planner', 'planner', node_name='planner',
                                 params={'scenario': 'quick', 'scheme': 'P1', 'service_timeout_s': 30.0},
                                 ready_nodes=['planner'], ready_services=['/planner/plan'], timeout=60.0)
        failed = test_node.next(statuses, 120.0, 'failed status', lambda m: m.phase == 'failed')
        assert 'beamformer answer refused' in failed.message and 'NaN' in failed.message, failed.message
        # still answers: a new planning run is accepted (and refused again by its beamformer)
        r = test_node.call(Trigger, '/planner/plan', Trigger.Request(), timeout=30.0)
        assert r.success, r.message
        test_node.next(statuses, 120.0, 'second failed status', lambda m: m.phase == 'failed')
        assert len(answers) >= 2
        assert 'Traceback' not in planner.output()
    finally:
        test_node.node.destroy_service(srv)
