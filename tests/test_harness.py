"""The harness itself, proven with test-local helper processes (the round trip of every
isac_msgs type through another process is in test_harness_roundtrip.py): the
SolveBeamforming service answers from another process; params files reach the node; a
user's plain rclpy script works after sourcing the workspace; exit codes are checked."""
import signal
import subprocess
from pathlib import Path

import pytest

from graph import ROOT, GraphError, latched_qos, python_cmd

HELPERS = Path(__file__).parent / 'helpers'
import sys
sys.path.insert(0, str(HELPERS))
from msg_tools import ISAC_MSG_TYPES  # noqa: E402

ECHO_TOPICS = [f'/harness/out/{n}' for n in ISAC_MSG_TYPES]


def start_echo(graph, greeting='hello'):
    return graph.start('msg_echo', python_cmd(HELPERS / 'msg_echo.py'), node_name='msg_echo',
                       params={'greeting': greeting}, ready_nodes=['msg_echo'],
                       ready_topics=ECHO_TOPICS, ready_services=['/harness/solve'])


def test_service_params_and_output(graph, test_node):
    from isac_msgs.srv import SolveBeamforming
    from geometry_msgs.msg import Point
    from isac_msgs.msg import FlightStatus
    proc = start_echo(graph, greeting='from the params file')
    proc.wait_for_output('msg_echo ready', stream='stderr')
    status = test_node.wait_for_message(FlightStatus, '/harness/status', qos=latched_qos())
    assert status.message == 'from the params file'
    req = SolveBeamforming.Request(positions=[Point(x=1.0, y=2.0), Point(x=10.0, y=-4.0)])
    resp = test_node.call(SolveBeamforming, '/harness/solve', req)
    assert resp.success and [s.weighted_sum_rate for s in resp.slots] == [3.0, 6.0]
    assert [s.slot for s in resp.slots] == [0, 1]
    bad = test_node.call(SolveBeamforming, '/harness/solve', SolveBeamforming.Request())
    assert not bad.success and bad.message == 'no positions'


def test_readiness_timeout_names_the_process(graph):
    with pytest.raises(GraphError, match="process 'never_ready'.*topic /not/there"):
        graph.start('never_ready', python_cmd(HELPERS / 'msg_echo.py'), node_name='never_ready',
                    ready_topics=['/not/there'], timeout=3.0)
    # Let it finish starting (a loaded machine may still be importing rclpy after 3 s): the
    # teardown's SIGINT must then find a running node that exits cleanly.
    graph.procs['never_ready'].wait_for_output('msg_echo ready', timeout=60.0, stream='stderr')


def test_early_exit_is_reported_with_output(graph):
    graph.expected_exit['crasher'] = (1,)
    with pytest.raises(GraphError, match=r"(?s)'crasher' exited with 1.*boom"):
        graph.start('crasher', ['bash', '-c', 'echo boom >&2; exit 1'], ready_nodes=['x'])


def test_sigint_exit_code_is_zero_for_a_clean_node(graph):
    proc = start_echo(graph)
    proc.wait_for_output('msg_echo ready', stream='stderr', timeout=60.0)
    proc.signal(signal.SIGINT)
    assert proc.wait_exit(10.0) == 0


def test_user_script_after_sourcing_the_workspace(graph, tmp_path):
    """A plain rclpy script, written as a user would, run in a shell that sourced the
    workspace: it publishes and receives every isac_msgs type and calls SolveBeamforming
    served by another process."""
    start_echo(graph)
    script = ROOT / 'examples' / 'user_roundtrip.py'
    out = subprocess.run(['bash', '-c', f'source "{ROOT}/tools/env.sh" && python "{script}" /harness/solve'],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    for name in ISAC_MSG_TYPES:
        assert f'received {name}' in out.stdout
    assert 'service answered 2 slots' in out.stdout
