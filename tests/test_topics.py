"""Names of the graph under a namespace (isac_common.topics): the table's names are relative,
``qualified`` expands them as rcl does (rclpy's own expansion is the reference), namespaces are
validated as rcl validates them, the recorder's plan keeps to its namespace, the mission's
conflict check and params file follow namespaces, and a real node started under a namespace
reads its parameters from the file the mission writes."""
from __future__ import annotations

import subprocess

import pytest
import yaml

from isac_common import topics
from mission_run import ISAC
from graph import isac_env

NAMESPACES = ('/', '/uav1', '/fleet/uav_2', '/a/b/c')


def test_every_name_of_the_table_is_relative() -> None:
    names = [t.name for t in topics.PRODUCT_TOPICS] + [topics.SOLVE_BEAMFORMING, topics.LIVE_SCENE, topics.LIVE_TF]
    assert all(n and not n.startswith('/') for n in names), names
    # in the root namespace: the names every bag recorded before namespaces holds
    assert {topics.qualified(t.name) for t in topics.MISSION_TOPICS} == {
        '/isac/scenario', '/isac/planner/status', '/isac/plan/control_profile', '/isac/plan/waypoints',
        '/isac/plan/path', '/isac/plan/beamforming', '/clock', '/uav/odometry', '/uav/control',
        '/uav/flight_status', '/uav/disturbance_estimate', '/isac/beamforming', '/isac/sensing/beam_pattern_gain', '/isac/comm/rates',
        '/isac/world/users', '/isac/users', '/isac/sensing/tasks'}
    assert topics.qualified(topics.SOLVE_BEAMFORMING) == '/isac_beamformer/solve'


@pytest.mark.parametrize('namespace', NAMESPACES)
def test_qualified_is_rcl_expansion(namespace: str) -> None:
    from rclpy.expand_topic_name import expand_topic_name
    for t in topics.PRODUCT_TOPICS:
        assert topics.qualified(t.name, namespace) == expand_topic_name(t.name, 'planner', namespace)
        assert topics.relative(topics.qualified(t.name, namespace), namespace) == t.name
    assert topics.qualified('/abs/name', namespace) == '/abs/name'


def test_qualified_by_hand() -> None:
    assert topics.qualified('uav/odometry', 'uav1') == '/uav1/uav/odometry'      # 'uav1' is '/uav1'
    assert topics.qualified('clock', '/fleet/uav2') == '/fleet/uav2/clock'
    assert topics.relative('/isac/scenario', '/uav1') is None                     # another graph's
    assert topics.relative('/uav1x/isac/scenario', '/uav1') is None
    assert topics.relative('/uav1', '/uav1') is None


@pytest.mark.parametrize('text', ['/', 'uav1', '/uav1', '/fleet/uav_2', '_x', 'a1/b2'])
def test_valid_namespaces(text: str) -> None:
    from rclpy.validate_namespace import validate_namespace
    assert topics.namespace_error(text) == ''
    ns = topics.normalize_namespace(text)
    assert ns.startswith('/') and validate_namespace(ns)


@pytest.mark.parametrize('text,why', [
    ('', 'must not be empty'), ('uav1/', 'empty token'), ('//uav1', 'empty token'), ('/a//b', 'empty token'),
    ('1uav', "'1uav'"), ('uav-1', "'uav-1'"), ('uav 1', "'uav 1'"), ('~/x', "'~'"), ('/a/{ns}', "'{ns}'"),
    ('x' * 201, 'at most 200'),
    # a graph at / records /uav/... and /isac/...: a namespace may not begin like the table's names
    ('uav', "first token 'uav'"), ('/isac/fleet', "first token 'isac'"), ('clock', "first token 'clock'"),
])
def test_invalid_namespaces(text: str, why: str) -> None:
    assert why in topics.namespace_error(text)
    with pytest.raises(ValueError, match='is not a ROS namespace'):
        topics.normalize_namespace(text)
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace
    if text and text.lstrip('/').split('/')[0] not in ('uav', 'isac', 'clock') and len(text) <= 200:
        with pytest.raises(InvalidNamespaceException):   # rcl refuses it too
            validate_namespace(text if text.startswith('/') else '/' + text)


def test_the_recorder_plans_only_its_namespace() -> None:
    from isac_bringup.recorder import DEFAULT_INCLUDE_REGEX, discovered_plans, initial_plans, wanted_names
    wanted = wanted_names([t.name for t in topics.MISSION_TOPICS], '/uav1')
    assert '/uav1/isac/scenario' in wanted and '/uav1/clock' in wanted and len(wanted) == len(topics.MISSION_TOPICS) == 17
    known, unknown = initial_plans(sorted(wanted), '/uav1')
    assert {p.topic for p in known} == wanted and unknown == []
    graph = [('/isac/scenario', ['isac_msgs/msg/Scenario']), ('/uav2/isac/scenario', ['isac_msgs/msg/Scenario']),
             ('/uav1/isac/markers', ['visualization_msgs/msg/MarkerArray']), ('/uav1/uav/extra', ['std_msgs/msg/Int32']),
             ('/clock', ['rosgraph_msgs/msg/Clock']), ('/uav1/other', ['std_msgs/msg/Int32'])]
    plans = discovered_plans(graph, wanted, DEFAULT_INCLUDE_REGEX, set(), lambda t: [(True, False)], '/uav1')
    assert sorted(p.topic for p in plans) == ['/uav1/isac/markers', '/uav1/uav/extra']
    # the root recorder: what it always recorded, none of /uav1's or /uav2's
    plans = discovered_plans(graph, wanted_names(['isac/scenario']), DEFAULT_INCLUDE_REGEX, set(),
                             lambda t: [(True, False)])
    assert [p.topic for p in plans] == ['/isac/scenario']


def test_graph_conflicts_take_namespaces_into_account() -> None:
    from isac_bringup.mission_processes import NODES, graph_conflicts, node_name
    ours = tuple(node_name(n, '/uav1') for n in NODES)
    other = [node_name(n, '/uav2') for n in NODES] + [node_name(n) for n in NODES]
    assert graph_conflicts(other + list(ours), ours, set(ours)) == []         # other namespaces: no clash
    assert graph_conflicts(other + ['/uav1/plant'], ours, set()) == ['/uav1/plant']
    assert graph_conflicts(other + ['/uav1/plant'] * 2, ours, {'/uav1/plant'}) == ['/uav1/plant']


def test_a_node_under_the_namespace_reads_the_mission_params_file(tmp_path) -> None:
    """The params file `isac mission --namespace` gives its nodes: a real rclpy node started with
    the same ``--ros-args`` reads its values (a node-name key would not match it)."""
    from isac_bringup.mission import Mission, parse_args
    m = Mission(parse_args(['--scenario', 'quick', '--out', str(tmp_path / 'run'), '--namespace', 'uav1',
                            '--seed', '1234']))
    m.prepare()
    record = yaml.safe_load((tmp_path / 'run' / 'params.yaml').read_text())
    assert record['plant']['ros__parameters']['seed'] == 1234            # the run's record: node names
    import rclpy
    args = m.command('plant')[1:]   # what the plant process is started with, its executable aside
    assert args[:5] == ['--ros-args', '-r', '__node:=plant', '-r', '__ns:=/uav1']
    ctx = rclpy.Context()
    rclpy.init(args=args, context=ctx)
    try:
        node = rclpy.create_node('plant', context=ctx)
        assert node.get_fully_qualified_name() == '/uav1/plant'
        assert node.declare_parameter('seed', 0).value == 1234
        assert node.declare_parameter('scenario', '').value == str((tmp_path / 'run' / 'scenario.yaml').resolve())
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize('ns', ['uav-1', '', 'uav1/', 'uav'])
def test_mission_refuses_a_bad_namespace_before_start(tmp_path, ns: str) -> None:
    out = tmp_path / 'run'
    r = subprocess.run([ISAC, 'mission', '--scenario', 'quick', '--out', str(out), '--namespace', ns],
                       capture_output=True, text=True, timeout=120, env=isac_env())
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and '--namespace' in lines[0] and 'not a ROS namespace' in lines[0], \
        r.stderr
    assert not out.exists()
