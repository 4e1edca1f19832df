"""Graph tests of `isac bag info|play`: record a small mission (plant flying a plan, with
test-local publishers for the other contract topics), check `bag info` against the bag,
replay it at --rate 2 into a fresh recorder (same counts, identical payloads, latched
topics offered transient_local, relative timing halved), and replay one topic with
--topics into a test subscriber."""
from __future__ import annotations

import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from graph import ISAC, ROOT, isac_env, latched_qos

from bag_compare import differences, read_bag, recorded as _recorded  # noqa: E402
from bag_samples import LATCHED, samples  # noqa: E402

# Topics the test publishes itself (the plant publishes /clock, /uav/*; the plan is real).
SAMPLE_TOPICS = ['/isac/scenario', '/isac/planner/status', '/isac/plan/path', '/isac/plan/beamforming',
                 '/isac/beamforming', '/isac/sensing/beam_pattern_gain', '/isac/comm/rates']


def isac(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([ISAC, *args], env=isac_env(), cwd=str(ROOT), capture_output=True,
                          text=True, timeout=timeout)


def _drain(q) -> list:
    out = []
    while not q.empty():
        out.append(q.get())
    return out


def start_recorder(graph, name: str, out: Path):
    proc = graph.run_node(name, 'isac_bringup', 'recorder', node_name=name,
                          # random sample field values: recorded as sent (byte faithfulness under test)
                          params={'output': str(out), 'flush_period_s': 0.5, 'check_content': False},
                          ready_nodes=[name])
    proc.wait_for_output('recorder ready', timeout=20.0)
    return proc


def plan():
    from geometry_msgs.msg import Point
    from isac_msgs.msg import Waypoints
    t = np.linspace(0.0, 3.0, 31)
    wp = Waypoints(scheme='P0', t=t.tolist(), position=[Point(x=450.0 + 5.0 * s, y=525.0, z=100.0) for s in t])
    wp.header.stamp.sec = 3
    return wp


def record_mission(graph, test_node, out: Path) -> None:
    """Recorder + plant (real_time_factor 5) flying a 3 s plan + sample publishers."""
    from isac_msgs.msg import FlightStatus, Waypoints
    from isac_common.qos import STREAM_QOS
    from nav_msgs.msg import Odometry
    rec = start_recorder(graph, 'recorder_a', out)
    graph.run_node('plant', 'uav_dynamics_sim', 'plant', node_name='plant',
                   # no lock-step: the /isac/beamforming samples of this test are not a beam schedule
                   params={'scenario': 'quick', 'real_time_factor': 5.0, 'lock_step': False},
                   ready_nodes=['plant'], ready_topics=['/uav/odometry'])
    pubs: dict = {}
    try:
        for topic in SAMPLE_TOPICS:
            msgtype, msg = samples(1)[topic]
            pubs[topic] = test_node.publisher(type(msg), topic, latched_qos() if topic in LATCHED else 100)
        test_node.wait_for_subscribers('/isac/comm/rates', 1)
        for seed in range(3):   # three of each non-latched sample, one of each latched
            for topic in SAMPLE_TOPICS:
                if seed == 0 or topic not in LATCHED:
                    pubs[topic].publish(samples(seed)[topic][1])
            time.sleep(0.2)
        status = test_node.collect(FlightStatus, '/uav/flight_status', latched_qos())
        odom = test_node.collect(Odometry, '/uav/odometry', STREAM_QOS)
        pubs['/isac/plan/waypoints'] = test_node.publisher(Waypoints, '/isac/plan/waypoints', latched_qos())
        pubs['/isac/plan/waypoints'].publish(plan())
        test_node.next(status, 240.0, 'complete status', lambda m: m.state == 'complete')   # a bound only
        for topic in SAMPLE_TOPICS + ['/isac/plan/waypoints', '/uav/odometry', '/uav/flight_status']:
            rec.wait_for_output(f'first message on {topic}', timeout=20.0)
        # the tail of the flight reaches the recorder: every odometry sample this node received
        # (reliable) is in the recorder's file before it is stopped
        flown = _drain(odom)
        deadline = time.monotonic() + 60.0
        while _recorded(out, lambda tp: tp == '/uav/odometry') < len(flown):
            assert time.monotonic() < deadline, f'recorder holds fewer than {len(flown)} odometry samples'
            time.sleep(0.1)
        assert rec.stop() == 0
    finally:   # no latched sample may outlive the recording (it would reach recorder B)
        for p in pubs.values():
            test_node.node.destroy_publisher(p)


def test_bag_info_and_replay_into_a_fresh_recorder(graph, test_node, tmp_path):
    from isac_msgs.msg import Scenario
    from rclpy.qos import DurabilityPolicy
    a, b = tmp_path / 'a', tmp_path / 'b'
    record_mission(graph, test_node, a)
    types, data, stamps = read_bag(a)
    assert set(SAMPLE_TOPICS) <= set(types) and data['/uav/odometry'] and data['/clock']

    # bag info: rosbag2's table, with the counts that are in the bag
    res = isac('bag', 'info', str(a))
    assert res.returncode == 0, res.stderr
    info = res.stdout
    assert info.startswith('\nFiles:             ') and 'Storage id:        mcap\n' in info
    counts = {m[0]: (m[1], int(m[2])) for m in re.findall(
        r'Topic: (\S+) \| Type: (\S+) \| Count: (\d+) \| Serialization Format: cdr', info)}
    assert counts == {t: (types[t], len(data[t])) for t in types}
    assert int(re.search(r'^Messages:          (\d+)$', info, re.M).group(1)) == sum(map(len, data.values()))
    all_t = [t for ts in stamps.values() for t in ts]
    span_a = (max(all_t) - min(all_t)) * 1e-9
    duration = float(re.search(r'^Duration:          ([0-9.]+)s$', info, re.M).group(1))
    assert duration == pytest.approx(span_a, abs=2e-3)

    # bag play --rate 2 into a fresh recorder (the plant is stopped: its latched status
    # would reach the new recorder too)
    assert graph.procs['plant'].stop() == 0
    # The player waits for a subscriber on every topic (--wait-for-subscribers 1): its offers are
    # read from the graph before recorder B exists, so it cannot have played and exited meanwhile.
    play = graph.start('play', [ISAC, 'bag', 'play', str(a), '--rate', '2', '--wait-for-subscribers', '1'],
                       ros_args=False)
    offered = {}
    deadline = time.monotonic() + 120.0
    while len(offered) < 2:   # the player's offers, seen in the graph
        assert play.returncode is None and time.monotonic() < deadline, (offered, play.output())
        for topic in ('/isac/scenario', '/uav/flight_status'):
            for i in test_node.node.get_publishers_info_by_topic(topic):
                if i.node_name.startswith('_isac_cli_player'):
                    offered[topic] = i.qos_profile.durability
        time.sleep(0.05)
    rec_b = start_recorder(graph, 'recorder_b', b)
    assert play.wait_exit(120.0) == 0, play.output()
    play.join_output()
    assert re.search(rf'played {sum(map(len, data.values()))} messages on {len(types)} topics',
                     play.output('stdout')), play.output()
    assert offered == {t: DurabilityPolicy.TRANSIENT_LOCAL for t in ('/isac/scenario', '/uav/flight_status')}
    # the replay's tail reaches recorder B: every reliable message of A is in B's file
    want = sum(len(v) for tp, v in data.items() if tp != '/clock')
    deadline = time.monotonic() + 60.0
    while _recorded(b, lambda tp: tp != '/clock') < want:
        assert time.monotonic() < deadline, f'recorder B holds fewer than {want} messages'
        time.sleep(0.1)
    assert rec_b.stop() == 0
    diffs = differences(a, b, best_effort=('/clock',))    # /clock is best effort: may drop
    assert diffs == [], (diffs, play.output())
    # --rate 2 in wall time, load-proof: the player slept until the last message's target, so it
    # took at least half of A's span (a loaded machine only makes it longer). The schedule itself
    # (relative timing divided by the rate) is checked exactly with an injected clock in
    # test_play_schedule_divides_the_recorded_timing_by_the_rate.
    all_t = sorted(t for ts in stamps.values() for t in ts)
    took = float(re.search(r'messages on \d+ topics in ([0-9.]+) s', play.output('stdout')).group(1))
    assert took >= (all_t[-1] - all_t[0]) * 1e-9 / 2 - 1e-3, (took, span_a)

    # A late joiner gets the replayed latched scenario (transient_local), while the
    # player is still busy with the flight part of the bag.
    # The player plays in timestamp order: once a replayed odometry sample is here, the scenario
    # (the bag's first message) is out, and a subscriber created now joins late.
    from nav_msgs.msg import Odometry
    replayed = test_node.collect(Odometry, '/uav/odometry', qos=5000)
    late = graph.start('play_late', [ISAC, 'bag', 'play', str(a), '--topics', '/isac/scenario', '/uav/odometry'],
                       ros_args=False)
    test_node.next(replayed, 60.0, 'a replayed odometry sample')
    assert late.returncode is None, 'the player ended before the late joiner subscribed'
    got = test_node.wait_for_message(Scenario, '/isac/scenario', timeout=10.0, qos=latched_qos())
    assert got == samples(0)['/isac/scenario'][1]
    assert late.wait_exit(60.0) == 0, late.output()

    # --topics: one topic only, at rate 4, into a raw test subscriber: the recorded bytes
    import queue
    raw: queue.Queue = queue.Queue()
    sub = test_node.node.create_subscription(Odometry, '/uav/odometry', raw.put, 5000, raw=True)
    play2 = graph.start('play2', [ISAC, 'bag', 'play', str(a), '--topics', '/uav/odometry', '--rate', '4',
                                  '--wait-for-subscribers', '1'], ros_args=False)
    assert play2.wait_exit(120.0) == 0, play2.output()
    play2.join_output()
    n = len(data['/uav/odometry'])
    assert f'played {n} messages on 1 topics' in play2.output('stdout')
    got = [test_node.next(raw, 10.0, 'replayed odometry') for _ in range(n)]
    assert got == data['/uav/odometry'] and raw.empty()
    test_node.node.destroy_subscription(sub)
    res = isac('bag', 'play', str(a), '--topics', '/no/such')
    lines = res.stderr.strip().splitlines()
    assert res.returncode != 0 and len(lines) == 1 and 'none of the topics /no/such' in lines[0], res.stderr


def test_bag_errors_are_one_line_and_nonzero(tmp_path):
    broken = tmp_path / 'killed'
    broken.mkdir()
    (broken / 'killed_0.mcap').write_bytes(b'\x89MCAP0\r\n')
    cases = {
        ('bag', 'info', str(tmp_path / 'none')): 'does not exist',
        ('bag', 'info', str(broken)): 'repair',
        ('bag', 'play', str(tmp_path / 'none')): 'does not exist',
        ('bag', 'play', str(broken), '--rate', '0'): '--rate must be positive',
    }
    from concurrent.futures import ThreadPoolExecutor
    with ThreadPoolExecutor(len(cases)) as pool:
        results = list(pool.map(lambda c: isac(*c), cases))
    for (cmd, expect), res in zip(cases.items(), results):
        lines = res.stderr.strip().splitlines()
        assert res.returncode != 0 and len(lines) == 1 and expect in lines[0], (cmd, res.stderr)


def test_play_schedule_divides_the_recorded_timing_by_the_rate(test_node, tmp_path):
    """The player's pass over a bag (the synthetic mission bag: receive times at half the mission's
    speed) with an injected clock: every message is published at exactly (t_i - t_0) / rate after
    the start, in timestamp order, whatever the machine's load."""
    from isac_analysis.bag_io import open_reader
    from isac_tools.ros2cli.bag import _play_once
    from isac_tools.ros2cli.msgyaml import get_interface
    from synthetic_bag import write_bag
    bag = tmp_path / 'synthetic'
    write_bag(bag)
    for rate in (2.0, 0.5):
        now = [100.0]
        published: list = []

        class Timed:   # a real publisher (on a scratch topic), its publish times on the injected clock
            def __init__(self, pub):
                self.pub = pub

            def publish(self, raw):
                published.append(now[0])
                self.pub.publish(raw)

        def sleep(dt):
            assert dt > 0
            now[0] += dt
        reader = open_reader(bag)
        try:
            pubs = {c.id: Timed(test_node.publisher(get_interface(c.msgtype, 'msg'), f'/schedule_test{c.topic}', 10))
                    for c in reader.connections}
            counts = {c.topic: 0 for c in reader.connections}
            _play_once(reader, list(reader.connections), pubs, counts, rate, clock=lambda: now[0], sleep=sleep)
            stamps = sorted(t for _c, t, _r in reader.messages())
        finally:
            reader.close()
        expect = 100.0 + (np.array(stamps) - stamps[0]) * 1e-9 / rate
        assert sum(counts.values()) == len(stamps) == len(published)
        np.testing.assert_allclose(published, expect, rtol=0, atol=1e-9)
        for p in pubs.values():
            test_node.node.destroy_publisher(p.pub)
