"""isac_bringup.lifeline without ROS: a parent process started a child with
``preexec_die_with_parent`` (how a mission starts its nodes, each in a session of its own) and
a child armed with ``ParentWatch`` (how a mission watches the worker that started it); the
parent is SIGKILLed. The first child is killed by the kernel, the second notices which parent
it lost; neither outlives the parent."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import psutil

PARENT = textwrap.dedent('''
    import os, subprocess, sys, time
    from isac_bringup.lifeline import PARENT_PID_ENV, preexec_die_with_parent
    import signal
    node = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'], start_new_session=True,
                            preexec_fn=preexec_die_with_parent(signal.SIGKILL))
    watcher = subprocess.Popen([sys.executable, '-c', sys.argv[1], sys.argv[2]], start_new_session=True,
                               env=dict(os.environ, **{PARENT_PID_ENV: str(os.getpid())}))
    print(node.pid, watcher.pid, flush=True)
    time.sleep(120)
''')
WATCHER = textwrap.dedent('''
    import os, sys, threading, time
    from isac_bringup.lifeline import ParentWatch
    done = threading.Event()
    def lost(pid):
        open(sys.argv[1], 'w').write(f'lost {pid}')
        done.set()
    ParentWatch(lost)
    open(sys.argv[1] + '.armed', 'w').close()      # the parent to watch is recorded: the test may kill it
    done.wait(120)
''')


def _until(condition, timeout: float) -> bool:
    """Whether ``condition()`` became true within ``timeout`` s (polled every 50 ms)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False


def _gone(pid: int, timeout: float) -> bool:
    def gone() -> bool:
        try:
            return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return True
    return _until(gone, timeout)


def test_children_do_not_outlive_a_killed_parent(tmp_path):
    report = tmp_path / 'lost.txt'
    parent = subprocess.Popen([sys.executable, '-c', PARENT, WATCHER, str(report)], stdout=subprocess.PIPE,
                              text=True)
    node = watcher = None
    try:
        node, watcher = (int(x) for x in parent.stdout.readline().split())
        assert psutil.Process(node).ppid() == parent.pid and psutil.Process(watcher).ppid() == parent.pid
        # the node child is armed once Popen returned (preexec runs before exec); the watcher says so
        armed = tmp_path / 'lost.txt.armed'
        assert _until(armed.exists, 60), 'the watcher never armed its ParentWatch'
        assert not report.exists()
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait(10)
        assert _gone(node, 10), 'the child armed with preexec_die_with_parent outlived its parent'
        assert _gone(watcher, 10), 'the child with a ParentWatch outlived its parent'
        assert report.read_text() == f'lost {parent.pid}'
    finally:
        for pid in (node, watcher):
            if pid is not None:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        if parent.poll() is None:
            parent.kill()
            parent.wait()
