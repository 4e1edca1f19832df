"""isac_common.node_runtime.run_node's exit rules, in a fresh interpreter (rclpy.init per process):
an RCLError raised after the context was shut down (rclpy's SIGINT handler racing the executor's
wait set: "the given context is not valid") is a clean stop; the same error while the context is
still up is a real error and propagates."""
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent('''
    import rclpy
    from isac_common.node_runtime import RCLError, run_node

    def shut_then_fail():
        rclpy.shutdown()          # what the signal handler does
        raise RCLError('failed to initialize wait set: the given context is not valid')

    run_node(shut_then_fail)
    print('clean stop', flush=True)

    def fail_while_up():
        raise RCLError('a real middleware failure')

    try:
        run_node(fail_while_up)
    except RCLError as exc:
        print('raised:', exc, flush=True)
''')


def test_rclerror_after_shutdown_is_a_clean_stop_and_propagates_otherwise():
    res = subprocess.run([sys.executable, '-c', SCRIPT], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines() == ['clean stop', 'raised: a real middleware failure'], (res.stdout, res.stderr)
