"""Graph tests of the ros2cli-like verbs (`isac topic|service|node|param`) against running
nodes: beamformer, sensing monitor, world node and a plant flying a plan in real time
(real_time_factor 1.0), with test-local publishers standing in for the planner.

The tests of this module share one graph (module fixture) and run in file order:
discovery and service call first, then the flight (echo, hz), then parameters and errors.
"""
from __future__ import annotations

import re
import subprocess
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import pytest
import yaml

from graph import ISAC, ROOT, Graph, Proc, isac_env, latched_qos, write_params

# The contract topic table (isac_common.topics)
from isac_bringup.recorder import MISSION_TOPICS

def isac(*args: str, timeout: float = 90.0) -> subprocess.CompletedProcess:
    """Run `./isac ARGS` to completion, capturing its output."""
    return subprocess.run([ISAC, *args], env=isac_env(), cwd=str(ROOT), capture_output=True,
                          text=True, timeout=timeout)


def isac_many(*commands: tuple[str, ...]) -> list[subprocess.CompletedProcess]:
    """Several `./isac` commands at once (each is a process; discovery dominates)."""
    # At most 4 at a time: on a loaded 2-core machine more concurrent participants slow
    # discovery down for everyone.
    with ThreadPoolExecutor(min(4, len(commands))) as pool:
        return list(pool.map(lambda c: isac(*c), commands))


def ok(res: subprocess.CompletedProcess) -> str:
    assert res.returncode == 0, f'{res.args[1:]} exited {res.returncode}:\n{res.stdout}\n{res.stderr}'
    return res.stdout


def _node_cmd(g: Graph, package: str, exe: str, node_name: str, params: dict) -> list[str]:
    return [ISAC, 'run', package, exe, '--ros-args', '-r', f'__node:={node_name}',
            '--params-file', str(write_params(g.tmpdir, node_name, params))]


@pytest.fixture(scope='module')
def live(test_node, tmp_path_factory):
    """beamformer + sensing_monitor + plant (real time), started together; exit codes
    checked after the module (clean stop on SIGINT)."""
    from isac_msgs.msg import DisturbanceEstimate, PlannerStatus, Scenario, SensingTasks
    from nav_msgs.msg import Path
    g = Graph(test_node, tmp_path_factory.mktemp('cli_topic'))
    specs = {
        'beamformer': ('isac_beamformer', 'beamformer', 'isac_beamformer', {'scenario': 'quick', 'workers': 1},
                       dict(services=['/isac_beamformer/solve'])),
        'monitor': ('isac_beamformer', 'sensing_monitor', 'sensing_monitor', {'scenario': 'quick'},
                    dict(nodes=['sensing_monitor'], topics=['/isac/sensing/beam_pattern_gain'])),
        'plant': ('uav_dynamics_sim', 'plant', 'plant', {'scenario': 'quick', 'real_time_factor': 1.0},
                  dict(nodes=['plant'], topics=['/uav/odometry', '/uav/flight_status'])),
        'world': ('isac_world', 'world', 'isac_world', {'scenario': 'quick', 'world': 'walk'},
                  dict(nodes=['isac_world'], topics=['/isac/world/users', '/isac/users'])),
    }
    for name, (pkg, exe, node_name, params, _) in specs.items():
        g.procs[name] = Proc(name, _node_cmd(g, pkg, exe, node_name, params), isac_env(), ROOT)
    # Test-local stand-ins for the planner's topics, so the whole contract table is live.
    pubs = [test_node.publisher(Scenario, '/isac/scenario', latched_qos()),
            test_node.publisher(PlannerStatus, '/isac/planner/status', 10),
            test_node.publisher(Path, '/isac/plan/path', latched_qos()),
            test_node.publisher(DisturbanceEstimate, '/uav/disturbance_estimate', 10),
            test_node.publisher(SensingTasks, '/isac/sensing/tasks', latched_qos())]
    try:
        for name, (*_, ready) in specs.items():
            g.wait_ready(g.procs[name], ready.get('nodes', ()), ready.get('topics', ()),
                         ready.get('services', ()), timeout=60.0)
        yield g
    finally:
        for p in pubs:
            test_node.node.destroy_publisher(p)
        codes = g.shutdown()
    assert codes == {n: 0 for n in codes}, f'unclean exits: {codes}'


def test_list_info_and_types_match_the_contract(live):
    topics, nodes, services, info, typ = isac_many(
        ('topic', 'list', '-t', '--spin-time', '4'), ('node', 'list', '--spin-time', '4'),
        ('service', 'list', '-t', '--spin-time', '4'),
        ('topic', 'info', '-v', '/uav/flight_status'), ('topic', 'type', '/uav/odometry'))
    listed = dict(re.fullmatch(r'(\S+) \[(.+)\]', line).groups() for line in ok(topics).splitlines())
    for topic, (msgtype, _kind) in MISSION_TOPICS.items():
        assert listed.get(topic) == msgtype, f'{topic}: listed as {listed.get(topic)}, DESIGN says {msgtype}'
    assert {'/isac_beamformer', '/sensing_monitor', '/plant', '/isac_world'} <= set(ok(nodes).split())
    assert not any(n.startswith('/_') for n in ok(nodes).split())   # CLI nodes are hidden
    assert '/isac_beamformer/solve [isac_msgs/srv/SolveBeamforming]' in ok(services).splitlines()
    text = ok(info)
    assert text.startswith('Type: isac_msgs/msg/FlightStatus\n\nPublisher count: 1\n\n')
    assert 'Node name: plant' in text and 'Durability: TRANSIENT_LOCAL' in text
    assert 'Reliability: RELIABLE' in text and 'Subscription count:' in text
    assert ok(typ).strip() == 'nav_msgs/msg/Odometry'


@pytest.fixture(scope='module')
def solved_slot(live, test_node):
    """One slot solved by the running beamformer (called from rclpy, not through a CLI verb): the
    beams the flight test publishes.  A fixture, so no test depends on another having run."""
    from geometry_msgs.msg import Point
    from isac_msgs.srv import SolveBeamforming
    resp = test_node.call(SolveBeamforming, '/isac_beamformer/solve',
                          SolveBeamforming.Request(positions=[Point(x=450.0, y=525.0, z=100.0)]), timeout=120.0)
    assert resp.success and resp.slots[0].status == 'optimal', resp.message
    return resp.slots[0]


def test_service_call_prints_a_valid_response(live):
    from isac_tools.ros2cli.msgyaml import set_message_fields
    from isac_common.scenario import load_scenario
    from isac_msgs.srv import SolveBeamforming
    from paper_formulas import beams_gains, paper_rates
    out = ok(isac('service', 'call', '/isac_beamformer/solve', 'isac_msgs/srv/SolveBeamforming',
                  '{positions: [{x: 450.0, y: 525.0, z: 100.0}]}'))
    assert out.count('requester: making request: isac_msgs.srv.SolveBeamforming_Request(') == 1
    response = yaml.safe_load(out.split('\nresponse:\n', 1)[1])
    assert response['success'] is True, response['message']
    assert len(response['slots']) == 1 and response['slots'][0]['status'] == 'optimal'
    # The printed YAML fits the type again (full round trip through our parser) ...
    msg = set_message_fields(SolveBeamforming.Response(), response)
    s = msg.slots[0]
    assert s.num_antennas * s.num_users == len(s.w_real)
    # ... and what it printed is a solution: its rates (11) and gains (12) are those of its beams
    scn = load_scenario('quick')
    w = (np.array(s.w_real) + 1j * np.array(s.w_imag)).reshape(s.num_users, s.num_antennas)
    gd = (np.array(s.gd_real) + 1j * np.array(s.gd_imag)).reshape(s.num_antennas, s.num_antennas)
    rates = paper_rates((450.0, 525.0), w, gd, scn)
    np.testing.assert_allclose(s.user_rates, rates, rtol=1e-9, atol=1e-12)
    assert s.weighted_sum_rate == pytest.approx(float(rates @ scn.user_weights), rel=1e-9) and s.weighted_sum_rate > 0
    gains = beams_gains((450.0, 525.0), w, gd, scn)
    np.testing.assert_allclose(s.target_gains_w, gains, rtol=1e-9)
    assert np.min(gains / scn.gain_thresholds_w) >= 1 - 1e-6


def _plan(duration_s: float = 8.0):
    """A model-free (P0) plan the plant flies without a control profile."""
    from geometry_msgs.msg import Point
    from isac_msgs.msg import Waypoints
    t = np.linspace(0.0, duration_s, int(duration_s * 10) + 1)
    wp = Waypoints(scheme='P0', t=t.tolist(),
                   position=[Point(x=450.0 + 5.0 * s, y=525.0, z=100.0) for s in t])
    wp.header.stamp.sec = 7
    return wp


def test_echo_and_hz_during_a_real_time_flight(live, test_node, solved_slot):
    from isac_common.scenario import load_scenario
    from isac_msgs.msg import SlotBeamforming, Waypoints
    scn = load_scenario('quick')
    rtf, rate_hz, decimation = (yaml.safe_load(ok(r).split(' is: ', 1)[1]) for r in isac_many(
        ('param', 'get', '/plant', 'real_time_factor'), ('param', 'get', '/plant', 'control_rate_hz'),
        ('param', 'get', '/plant', 'odometry_decimation')))
    configured = rate_hz * rtf / decimation
    assert configured == pytest.approx(100.0)                         # wall clock, when the machine keeps up

    # Beams in force for every slot (the solved slot, re-indexed): the monitor publishes gains.
    pub_beams = test_node.publisher(SlotBeamforming, '/isac/beamforming', 50)
    pub_plan = test_node.publisher(Waypoints, '/isac/plan/waypoints', latched_qos())
    try:
        _fly_and_measure(live, test_node, scn, pub_beams, pub_plan, solved_slot)
    finally:   # a latched plan left behind would reach later tests' subscribers
        test_node.node.destroy_publisher(pub_plan)
        test_node.node.destroy_publisher(pub_beams)


def _fly_and_measure(live, test_node, scn, pub_beams, pub_plan, slot: Any) -> None:
    from isac_tools.ros2cli.msgyaml import set_message_fields
    from isac_msgs.msg import BeamPatternGain, FlightStatus, SlotBeamforming
    test_node.wait_for_subscribers('/isac/beamforming', 2)   # monitor + plant
    for n in range(scn.num_slots):
        b = SlotBeamforming()
        set_message_fields(b, yaml.safe_load(_yaml(slot)))
        b.slot = n
        pub_beams.publish(b)

    # hz over a 200-message window of the real-time flight
    hz = live.start('hz', [ISAC, 'topic', 'hz', '/uav/odometry', '--window', '200'], ros_args=False)
    test_node.wait_for_subscribers('/uav/odometry', 2, timeout=30.0)   # monitor + hz
    # The echoes of the two volatile streams are subscribed before the flight starts: started
    # after it, a slow CLI start-up on a loaded machine could miss the whole 8 s flight.
    streams = ('/isac/sensing/beam_pattern_gain', '/uav/odometry')
    base = {t: test_node.node.count_subscribers(t) for t in streams}
    echoes = [subprocess.Popen([ISAC, *c], env=isac_env(), cwd=str(ROOT), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True) for c in (
        ('topic', 'echo', '--once', streams[0], '--timeout', '120'),
        ('topic', 'echo', '--once', streams[1], '--field', 'pose.pose.position', '--timeout', '120'))]
    try:
        deadline = time.monotonic() + 120.0
        while any(test_node.node.count_subscribers(t) < base[t] + 1 for t in streams):
            assert time.monotonic() < deadline, 'the echo CLIs did not subscribe within 120 s'
            assert all(e.poll() is None for e in echoes), [e.communicate() for e in echoes]
            time.sleep(0.1)
        flying = test_node.collect(FlightStatus, '/uav/flight_status', latched_qos())
        pub_plan.publish(_plan())
        test_node.next(flying, 60.0, 'flying status', lambda m: m.state == 'flying')
        outs = [e.communicate(timeout=180) for e in echoes]
    finally:
        for e in echoes:
            if e.poll() is None:
                e.kill()
    gain, pos = (subprocess.CompletedProcess(e.args, e.returncode, o, err) for e, (o, err) in zip(echoes, outs))
    status, = isac_many(('topic', 'echo', '--once', '/uav/flight_status', '--timeout', '30'))   # latched
    text = ok(gain)
    assert text.endswith('\n---\n')
    g = set_message_fields(BeamPatternGain(), yaml.safe_load(text.split('\n---\n')[0]))
    assert len(g.gains_w) == scn.num_targets and list(g.thresholds_w) == list(scn.gain_thresholds_w)
    assert 0 <= g.slot < scn.num_slots and g.header.frame_id == 'map'
    margins = 10 * np.log10(np.asarray(g.gains_w) / np.asarray(g.thresholds_w))
    assert g.min_margin_db == pytest.approx(float(margins.min()), rel=1e-9)
    assert g.violated == bool(np.any(np.asarray(g.gains_w) < np.asarray(g.thresholds_w)))
    p = yaml.safe_load(ok(pos).split('\n---\n')[0])
    assert set(p) == {'x', 'y', 'z'} and 450.0 <= p['x'] <= 500.0 and p['z'] == 100.0
    # Latched status, echoed late: the QoS adapted to the publisher (transient_local).
    st = yaml.safe_load(ok(status).split('\n---\n')[0])
    assert st['state'] in ('flying', 'complete') and st['header']['frame_id'] == 'map'

    # hz: its output on a live stream. The measured value is the machine's (a loaded machine runs
    # the plant slower than real time and delivers in bursts), so no figure of it is asserted;
    # each report's own arithmetic is (the average period lies between the min and max periods
    # of the same window), and the exact arithmetic in isac_tools/test/test_rate_meter.py.
    hz.wait_for_output('window: 200', timeout=120.0)       # a full 200-message window counted
    assert hz.stop() == 0
    reports = re.findall(r'average rate: ([0-9.]+)\n\tmin: ([0-9.]+)s max: ([0-9.]+)s std dev: ([0-9.]+)s '
                         r'window: (\d+)', hz.output('stdout'))
    assert reports, hz.output()
    for rate, lo, hi, _std, n in reports:
        rate, lo, hi = float(rate), float(lo), float(hi)
        assert rate > 0 and 1 <= int(n) <= 200, reports     # window: intervals counted (two messages: 1)
        # printed to 3 decimals: the bounds with the rounding of each figure
        assert 1.0 / (hi + 5e-4) - 5e-4 <= rate <= 1.0 / max(lo - 5e-4, 1e-9) + 5e-4, (rate, lo, hi)
    assert max(int(r[4]) for r in reports) == 200
    test_node.next(flying, 30.0, 'complete status', lambda m: m.state == 'complete')


def _yaml(msg: Any) -> str:
    from isac_tools.ros2cli.msgyaml import message_to_yaml
    return message_to_yaml(msg)


def test_param_set_get_dump(live):
    ok(isac('param', 'set', '/sensing_monitor', 'max_pending', '1500'))
    get, dump, hidden, read_only = isac_many(
        ('param', 'get', '/sensing_monitor', 'max_pending'), ('param', 'dump', '/sensing_monitor'),
        ('param', 'get', '--hide-type', '/plant', 'scenario'),
        ('param', 'set', '/plant', 'scenario', 'paper'))
    assert ok(get).strip() == 'Integer value is: 1500'
    params = yaml.safe_load(ok(dump))['/sensing_monitor']['ros__parameters']
    assert params['max_pending'] == 1500 and params['scenario'] == 'quick'
    assert ok(hidden).strip() == 'quick'
    assert read_only.returncode != 0 and 'Setting parameter failed' in read_only.stderr


def test_errors_are_one_line_and_nonzero(live):
    solve = ('service', 'call', '/isac_beamformer/solve')
    cases = {
        ('topic', 'echo', '/no/such/topic', '--spin-time', '1'): 'Could not determine the type',
        ('topic', 'echo', '/uav/odometry', 'no_pkg/msg/Nope'): 'unknown msg type',
        ('topic', 'echo', '/uav/flight_status', '--field', 'nope', '--timeout', '40'): "Invalid field 'nope'",
        ('topic', 'hz', '/no/such/topic', '--spin-time', '1'): 'Could not determine the type',
        ('topic', 'info', '/no/such/topic', '--spin-time', '1'): "Unknown topic '/no/such/topic'",
        solve + ('isac_msgs/srv/Nope',): 'unknown srv type',
        ('service', 'call', '/no/such/service', 'std_srvs/srv/Trigger', '--timeout', '1'): 'not available',
        solve + ('isac_msgs/srv/SolveBeamforming', '{positions: [{x: 1.0, q: 2.0}]}'): "no field 'q'",
        solve + ('isac_msgs/srv/SolveBeamforming', '{positions: 3}'): 'expected a list',
        solve + ('isac_msgs/srv/SolveBeamforming', '{positions: [{x: one}]}'): 'expected a number',
        ('param', 'get', '/no_such_node', 'x', '--spin-time', '1'): 'Node not found',
        ('param', 'get', '/plant', 'no_such_param'): 'Parameter not set',
        ('node', 'info', '/no_such_node', '--spin-time', '1'): 'Node not found',
    }
    for (cmd, expect), res in zip(cases.items(), isac_many(*cases)):
        lines = res.stderr.strip().splitlines()
        assert res.returncode != 0, f'{cmd} exited 0'
        assert len(lines) == 1 and expect in lines[0], (
            f'{cmd}: exit {res.returncode}, stderr {res.stderr!r}, stdout {res.stdout[-500:]!r}')
