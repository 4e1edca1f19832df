"""`isac topic pub`, `isac bag record` and `isac interface` as processes, against each other and
against the installed definitions: a message published with `topic pub --once` is what
`topic echo --once` prints; a latched one (transient_local) reaches a reader that starts
after it was sent; `bag record` of a publisher that sends exactly N messages, stopped with
SIGINT, leaves a closed bag whose `bag info` and an independent MCAP decoder both count N;
`interface show` prints the installed .msg file with nested types expanded."""
from __future__ import annotations

import re
import signal
import subprocess
from pathlib import Path

import pytest
import yaml

from graph import ISAC, ROOT, Proc, isac_env


def isac(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    return subprocess.run([ISAC, *args], env=isac_env(), cwd=str(ROOT), capture_output=True, text=True,
                          timeout=timeout)


def start(name: str, *args: str) -> Proc:
    return Proc(name, [ISAC, *args], isac_env(), ROOT)


def echo_message(out: str) -> dict:
    """The first YAML document of `topic echo` output (before its `---`)."""
    return yaml.safe_load(out.split('\n---', 1)[0])


VALUES = {'header': {'stamp': {'sec': 12, 'nanosec': 345}, 'frame_id': 'map'},
          'uav_position': {'x': 450.0, 'y': 525.0, 'z': 100.0},
          'user_rates': [1.5, 2.25, 0.0], 'weighted_sum_rate': 3.75, 'slot': 7}


def test_pub_once_is_what_echo_once_prints():
    echo = start('echo', 'topic', 'echo', '/cli_test/rates', 'isac_msgs/msg/CommRates', '--once', '--timeout', '120')
    try:
        pub = isac('topic', 'pub', '--once', '/cli_test/rates', 'isac_msgs/msg/CommRates', yaml.safe_dump(VALUES),
                   timeout=180)
        assert pub.returncode == 0, pub.stdout + pub.stderr
        assert 'publisher: beginning loop' in pub.stdout
        assert pub.stdout.count('publishing #1: isac_msgs.msg.CommRates(') == 1
        assert echo.wait_exit(120) == 0, echo.output()
        echo.join_output()
        assert echo_message(echo.output('stdout')) == VALUES
    finally:
        echo.stop()


def test_latched_pub_reaches_a_late_reader():
    """transient_local: the message is sent before the reader exists; echo adapts its QoS to
    the publisher and still gets it."""
    pub = start('pub', 'topic', 'pub', '--once', '-w', '0', '--keep-alive', '300', '--qos-durability',
                'transient_local', '/cli_test/status', 'isac_msgs/msg/FlightStatus',
                '{state: complete, t: 10.0, horizon_s: 10.0, message: latched}')
    try:
        pub.wait_for_output('publishing #1', timeout=120)
        echo = isac('topic', 'echo', '/cli_test/status', '--once', '--timeout', '60', timeout=180)
        assert echo.returncode == 0, echo.stdout + echo.stderr
        msg = echo_message(echo.stdout)
        assert (msg['state'], msg['t'], msg['horizon_s'], msg['message']) == ('complete', 10.0, 10.0, 'latched')
    finally:
        assert pub.stop() == 0, pub.output()   # SIGINT during keep-alive: clean exit


def test_pub_header_auto_and_errors():
    r = isac('topic', 'pub', '--once', '-w', '0', '/cli_test/x', 'isac_msgs/msg/CommRates', '{nope: 1}')
    assert r.returncode == 2 and 'Traceback' not in r.stderr
    assert r.stderr.strip().splitlines() == [r.stderr.strip()] and 'nope' in r.stderr
    r = isac('topic', 'pub', '--once', '/cli_test/x', 'isac_msgs/msg/NoSuchType', '{}')
    assert r.returncode == 2 and 'NoSuchType' in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = isac('topic', 'pub', '--once', '-w', '0', '/cli_test/x', 'isac_msgs/msg/CommRates', '[1, 2]')
    assert r.returncode == 2 and 'dictionary' in r.stderr
    r = isac('topic', 'pub', '--once', '-w', '0', '--keep-alive', '0', '/cli_test/x', 'isac_msgs/msg/CommRates',
             '{header: auto, slot: 1}')
    assert r.returncode == 0, r.stderr
    stamp = re.search(r'stamp=builtin_interfaces\.msg\.Time\(sec=(\d+)', r.stdout)
    assert stamp and int(stamp.group(1)) > 1_600_000_000      # 'auto' is the current (wall) time


def test_bag_record_counts_what_was_published_and_sigint_closes_the_bag(tmp_path):
    bag = tmp_path / 'rec'
    rec = start('record', 'bag', 'record', '-o', str(bag), '/cli_test/a', '/cli_test/b')
    try:
        rec.wait_for_output('recorder ready', timeout=120)
        # exactly 5 and 3 messages, each sent only once the recorder's subscription is matched
        pa = isac('topic', 'pub', '-t', '5', '-r', '20', '-w', '1', '-p', '0', '/cli_test/a', 'std_msgs/msg/String',
                  '{data: alpha}', timeout=180)
        pb = isac('topic', 'pub', '-t', '3', '-r', '20', '-w', '1', '-p', '0', '/cli_test/b', 'geometry_msgs/msg/Point',
                  '{x: 1.0, y: 2.0, z: 3.0}', timeout=180)
        assert pa.returncode == 0 and pb.returncode == 0, pa.stderr + pb.stderr
        rec.signal(signal.SIGINT)
        assert rec.wait_exit(60) == 0, rec.output()
    finally:
        rec.stop()
    rec.join_output()
    assert 'recorder summary: 8 messages on 2 topics' in rec.output()
    info = isac('bag', 'info', str(bag))
    assert info.returncode == 0, info.stderr
    assert 'Topic: /cli_test/a | Type: std_msgs/msg/String | Count: 5 |' in info.stdout
    assert 'Topic: /cli_test/b | Type: geometry_msgs/msg/Point | Count: 3 |' in info.stdout
    assert re.search(r'^Messages:\s+8$', info.stdout, re.M)
    # closed: an independent decoder reads every message back
    from mcap_ros2.reader import read_ros2_messages
    (mcap,) = bag.glob('*.mcap')
    got = [(m.channel.topic, m.ros_msg) for m in read_ros2_messages(str(mcap))]
    assert [m.data for t, m in got if t == '/cli_test/a'] == ['alpha'] * 5
    assert [(m.x, m.y, m.z) for t, m in got if t == '/cli_test/b'] == [(1.0, 2.0, 3.0)] * 3


def test_namespace_resolves_relative_names_of_pub_and_record(tmp_path):
    """--namespace NS: `topic pub` and `bag record` resolve a relative name in NS (as a node of a
    graph under NS does); the root graph's topic of the same relative name is not recorded; the
    bag names NS in its provenance (what `isac analyze` reads)."""
    bag = tmp_path / 'rec'
    rec = start('record', 'bag', 'record', '--namespace', 'cli_ns', '-o', str(bag), 'cli_test/a')
    try:
        rec.wait_for_output('recorder ready', timeout=120)
        pa = isac('topic', 'pub', '--namespace', 'cli_ns', '-t', '4', '-r', '20', '-w', '1', '-p', '0', 'cli_test/a',
                  'std_msgs/msg/String', '{data: inside}', timeout=180)
        root = isac('topic', 'pub', '-t', '2', '-r', '20', '-w', '0', '-p', '0', 'cli_test/a',
                    'std_msgs/msg/String', '{data: outside}', timeout=180)
        assert pa.returncode == 0 and root.returncode == 0, pa.stderr + root.stderr
        rec.signal(signal.SIGINT)
        assert rec.wait_exit(60) == 0, rec.output()
    finally:
        rec.stop()
    rec.join_output()
    from mcap_ros2.reader import read_ros2_messages
    (mcap,) = bag.glob('*.mcap')
    got = [(m.channel.topic, m.ros_msg.data) for m in read_ros2_messages(str(mcap))]
    assert got == [('/cli_ns/cli_test/a', 'inside')] * 4
    from isac_analysis.bag_io import bag_metadata
    from isac_analysis.provenance import RECORD
    assert bag_metadata(bag, RECORD)['namespace'] == '/cli_ns'
    for verb in (['topic', 'echo', 'x'], ['topic', 'pub', 'x', 'std_msgs/msg/String'], ['service', 'call', 'x', 'y'],
                 ['bag', 'record', '-o', str(tmp_path / 'new'), 'x']):
        r = isac(*verb, '--namespace', '1x')
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "--namespace: '1x' is not a ROS namespace" in r.stderr, r.stderr


def test_bag_record_refuses_bad_input(tmp_path):
    (tmp_path / 'exists').mkdir()
    for args, expect in ((['-o', str(tmp_path / 'exists'), '/a'], 'already exists'),
                         (['-o', str(tmp_path / 'new')], 'no topics'),
                         (['-o', str(tmp_path / 'new'), '-a', '/a'], '--all'),
                         (['-o', str(tmp_path / 'new'), '-e', '(unclosed'], 'regular expression')):
        r = isac('bag', 'record', *args)
        assert r.returncode == 2 and 'Traceback' not in r.stderr, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and expect in r.stderr, r.stderr
        assert not (tmp_path / 'new').exists()


def _msg_file(pkg_type: str) -> Path:
    from ament_index_python.packages import get_package_share_directory
    pkg, kind, name = pkg_type.split('/')
    return Path(get_package_share_directory(pkg)) / kind / f'{name}.{kind}'


def test_interface_show_prints_the_definition():
    r = isac('interface', 'show', 'isac_msgs/msg/SlotBeamforming')
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    top = [line for line in lines if not line.startswith('\t')]
    source = (ROOT / 'ros2_ws' / 'src' / 'isac_msgs' / 'msg' / 'SlotBeamforming.msg').read_text().splitlines()
    assert top == [s.rstrip() for s in source]
    i = lines.index(next(line for line in lines if line.startswith('std_msgs/Header header')))
    assert lines[i + 1:i + 5] == ['\tbuiltin_interfaces/Time stamp', '\t\tint32 sec', '\t\tuint32 nanosec',
                                  '\tstring frame_id']
    j = lines.index(next(line for line in lines if line.startswith('geometry_msgs/Point uav_position')))
    assert lines[j + 1:j + 4] == ['\tfloat64 x', '\tfloat64 y', '\tfloat64 z']
    bare = isac('interface', 'show', 'isac_msgs/msg/SlotBeamforming', '--no-comments').stdout.splitlines()
    assert bare[0] == 'std_msgs/Header header' and not any('#' in line or not line.strip() for line in bare)
    assert 'float64[] w_real' in bare and 'string message' in bare
    srv = isac('interface', 'show', 'isac_msgs/srv/SolveBeamforming').stdout.splitlines()
    assert '---' in srv
    assert [line for line in srv if not line.startswith('\t')] == \
        [s.rstrip() for s in _msg_file('isac_msgs/srv/SolveBeamforming').read_text().splitlines()]


def test_interface_list_and_errors():
    r = isac('interface', 'list')
    assert r.returncode == 0
    lines = r.stdout.splitlines()
    assert lines[0] == 'Messages:' and 'Services:' in lines and 'Actions:' in lines
    msgs = lines[1:lines.index('Services:')]
    names = sorted(p.stem for p in (ROOT / 'ros2_ws' / 'src' / 'isac_msgs' / 'msg').glob('*.msg'))
    assert [f'    isac_msgs/msg/{n}' for n in names] == [m for m in msgs if m.startswith('    isac_msgs/')]
    assert '    visualization_msgs/msg/MarkerArray' in msgs
    srvs = sorted(p.stem for p in (ROOT / 'ros2_ws' / 'src' / 'isac_msgs' / 'srv').glob('*.srv'))
    assert 'SolveBeamforming' in srvs and 'AddSensingTask' in srvs
    listed_srvs = lines[lines.index('Services:'):lines.index('Actions:')]
    assert [f'    isac_msgs/srv/{n}' for n in srvs] == [s for s in listed_srvs if s.startswith('    isac_msgs/')]
    pkg = isac('interface', 'package', 'isac_msgs').stdout.split()
    assert sorted(pkg) == sorted([f'isac_msgs/msg/{n}' for n in names] + [f'isac_msgs/srv/{n}' for n in srvs])
    for bad in ('isac_msgs/msg/Nope', 'nopkg/msg/X', 'isac_msgs/Nope'):
        r = isac('interface', 'show', bad)
        assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and 'Traceback' not in r.stderr, r.stderr
