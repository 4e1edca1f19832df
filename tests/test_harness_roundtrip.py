"""The harness itself: every isac_msgs type is published, received by another process (one echo
process for the module), echoed back and compared field by field."""
import queue
import random
import sys
import zlib
from pathlib import Path

import pytest

from graph import Graph, python_cmd

HELPERS = Path(__file__).parent / 'helpers'
sys.path.insert(0, str(HELPERS))
from msg_tools import ISAC_MSG_TYPES, fill, msg_class  # noqa: E402

ECHO_TOPICS = [f'/harness/out/{n}' for n in ISAC_MSG_TYPES]


def _echo_qos():
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def start_echo(graph):
    return graph.start('msg_echo', python_cmd(HELPERS / 'msg_echo.py'), node_name='msg_echo',
                       ready_nodes=['msg_echo'], ready_topics=ECHO_TOPICS, ready_services=['/harness/solve'])


@pytest.fixture(scope='module')
def echo(test_node, tmp_path_factory):
    """One echo process for the round trips of every type (a process per type only cost start-up
    time); its exit code is checked after the module."""
    g = Graph(test_node, tmp_path_factory.mktemp('echo'))
    try:
        start_echo(g)
        yield g
    finally:
        codes = g.shutdown()
    assert codes == {'msg_echo': 0}, codes


@pytest.mark.parametrize('type_name', ISAC_MSG_TYPES)
def test_every_type_round_trips_through_another_process(echo, test_node, type_name):
    cls = msg_class(type_name)
    # a fixed seed per type (hash() of a str changes with every process: a failure could not be replayed)
    sent = fill(cls(), random.Random(zlib.crc32(type_name.encode())))
    q: queue.Queue = queue.Queue()
    sub = test_node.node.create_subscription(cls, f'/harness/out/{type_name}', q.put, _echo_qos())
    pub = test_node.publisher(cls, f'/harness/in/{type_name}')
    try:
        test_node.wait_matched(pub)       # the writer has matched the echo's reader (volatile topic)
        pub.publish(sent)
        got = test_node.next(q, 30.0, f'/harness/out/{type_name}')
        for field in cls.get_fields_and_field_types():
            assert getattr(got, field) == getattr(sent, field), field
        assert got == sent
    finally:
        test_node.node.destroy_publisher(pub)
        test_node.node.destroy_subscription(sub)


