"""Graph test harness in the spirit of launch_testing, as plain pytest helpers.

- ``Graph.start`` runs a node (any command) as its own process, with a params YAML,
  captures stdout/stderr in threads, and waits until the node is *ready*: its node name,
  topics and services are discovered from a separate test node. On timeout it fails with
  the process name and its output.
- ``Proc.wait_for_output`` is ``assertWaitFor``; ``Proc.output`` holds what was printed.
- ``Graph.shutdown`` stops every process like launch does (SIGINT, SIGTERM after 5 s,
  SIGKILL after 5 s more) and returns the exit codes for post-shutdown checks.
- ``TestNode`` is an rclpy node in its own Context spun in a background thread, with
  event-based helpers (``wait_for_message``, ``collect``, ``call``): no sleeps.
"""
from __future__ import annotations

import os
import queue
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, Iterable

import yaml

ROOT = Path(__file__).resolve().parents[1]
ISAC = str(ROOT / 'isac')


class GraphError(AssertionError):
    pass


class Proc:
    """One process of the graph with its captured output."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], cwd: Path, stdin: bool = False):
        self.name = name
        self.cmd = cmd
        self._lines: dict[str, list[str]] = {'stdout': [], 'stderr': []}
        self._cond = threading.Condition()
        self.popen = subprocess.Popen(
            cmd, env=env, cwd=str(cwd), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            stdin=subprocess.PIPE if stdin else None,
            text=True, bufsize=1, start_new_session=True)
        self._threads = [threading.Thread(target=self._pump, args=(s,), daemon=True)
                         for s in ('stdout', 'stderr')]
        for t in self._threads:
            t.start()

    def _pump(self, stream: str) -> None:
        pipe = getattr(self.popen, stream)
        for line in pipe:
            with self._cond:
                self._lines[stream].append(line)
                self._cond.notify_all()
        pipe.close()

    def send(self, line: str) -> None:
        """One line to the process's stdin (started with ``stdin=True``)."""
        self.popen.stdin.write(line + '\n')
        self.popen.stdin.flush()

    def output(self, stream: str = 'all') -> str:
        with self._cond:
            if stream == 'all':
                return ''.join(self._lines['stdout']) + ''.join(self._lines['stderr'])
            return ''.join(self._lines[stream])

    def tail(self, n: int = 30) -> str:
        text = self.output()
        return '\n'.join(text.splitlines()[-n:])

    def join_output(self, timeout: float = 2.0) -> None:
        """After exit: wait until the pipes are drained, so ``output`` is complete."""
        for t in self._threads:
            t.join(timeout)

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def wait_for_output(self, text: str, timeout: float = 15.0, stream: str = 'all') -> str:
        """Wait until ``text`` appears in the process output (launch_testing's assertWaitFor)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                joined = (''.join(self._lines['stdout']) + ''.join(self._lines['stderr'])
                          if stream == 'all' else ''.join(self._lines[stream]))
                if text in joined:
                    return joined
                left = deadline - time.monotonic()
                if left <= 0:
                    raise GraphError(f'{self.name}: {text!r} not printed within {timeout:.0f} s; '
                                     f'output:\n{joined[-4000:]}')
                self._cond.wait(min(left, 0.2))

    def wait_exit(self, timeout: float) -> int:
        try:
            return self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            raise GraphError(f'{self.name} still running after {timeout:.0f} s; output:\n{self.tail()}')

    def signal(self, sig: int) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, sig) if sig == signal.SIGKILL else self.popen.send_signal(sig)

    def stop(self, sigint_timeout: float = 5.0, sigterm_timeout: float = 5.0) -> int:
        """SIGINT, then SIGTERM, then SIGKILL, as launch does on shutdown."""
        for sig, wait in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, sigterm_timeout),
                          (signal.SIGKILL, 5.0)):
            if self.popen.poll() is not None:
                break
            self.signal(sig)
            try:
                self.popen.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        self.join_output()
        return self.popen.returncode


def isac_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault('PYTHONUNBUFFERED', '1')
    env.setdefault('PYTHONFAULTHANDLER', '1')   # a process that crashes says where (stderr)
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def write_params(tmpdir: Path, node_name: str, params: dict[str, Any]) -> Path:
    """A ROS params YAML (``node_name: ros__parameters: ...``)."""
    path = Path(tempfile.mkstemp(prefix=f'{node_name}-', suffix='.yaml', dir=tmpdir)[1])
    path.write_text(yaml.safe_dump({node_name: {'ros__parameters': params}}))
    return path


class Graph:
    """Processes started by one test; ``shutdown`` is called by the fixture."""

    def __init__(self, test_node: 'TestNode', tmpdir: Path):
        self.test_node = test_node
        self.tmpdir = tmpdir
        self.procs: dict[str, Proc] = {}

    def start(self, name: str, cmd: list[str], *, params: dict[str, Any] | None = None,
              node_name: str | None = None, ready_nodes: Iterable[str] = (),
              ready_topics: Iterable[str] = (), ready_services: Iterable[str] = (),  # published topics
              timeout: float = 90.0, ros_args: bool = True, stdin: bool = False) -> Proc:
        cmd = list(cmd)
        if ros_args and (params or node_name):
            cmd += ['--ros-args']
            if node_name:
                cmd += ['-r', f'__node:={node_name}']
            if params:
                cmd += ['--params-file', str(write_params(self.tmpdir, node_name or '/**', params))]
        proc = Proc(name, cmd, isac_env(), ROOT, stdin=stdin)
        self.procs[name] = proc
        self.wait_ready(proc, ready_nodes, ready_topics, ready_services, timeout)
        return proc

    def run_node(self, name: str, package: str, executable: str, **kw: Any) -> Proc:
        """Start ``package executable`` as ``ros2 run`` would (through ./isac run)."""
        return self.start(name, [ISAC, 'run', package, executable], **kw)

    def wait_ready(self, proc: Proc, nodes: Iterable[str], topics: Iterable[str],
                   services: Iterable[str], timeout: float) -> None:
        nodes, topics, services = list(nodes), list(topics), list(services)
        deadline = time.monotonic() + timeout
        while True:
            if proc.returncode is not None:
                proc.join_output()
                raise GraphError(f'process {proc.name!r} exited with {proc.returncode} before it was '
                                 f'ready; output:\n{proc.tail(40)}')
            missing = self.test_node.missing(nodes, topics, services)
            if not missing:
                return
            if time.monotonic() > deadline:
                raise GraphError(f'process {proc.name!r} not ready within {timeout:.0f} s: '
                                 f'{", ".join(missing)} not discovered; output:\n{proc.tail(40)}')
            time.sleep(0.1)

    def shutdown(self) -> dict[str, int]:
        codes = {}
        for name, proc in reversed(list(self.procs.items())):
            codes[name] = proc.stop()
        return codes


class TestNode:
    """An rclpy node in its own Context, spun in a background thread."""

    __test__ = False  # not a pytest class

    def __init__(self, name: str = 'graph_test_node'):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=[])
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us
                if self._stop:
                    return
                raise

    def close(self) -> None:
        self._stop = True
        self._thread.join(2.0)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)

    # -- graph queries ---------------------------------------------------------------
    def missing(self, nodes: list[str], topics: list[str], services: list[str]) -> list[str]:
        out = []
        if nodes:
            have = {(ns.rstrip('/') + '/' + n) for n, ns in self.node.get_node_names_and_namespaces()}
            out += [f'node {n}' for n in nodes if ('/' + n.lstrip('/')) not in have]
        # A topic is ready when somebody publishes it: the name alone can come from this
        # test node's own subscriptions left by an earlier test.
        out += [f'topic {t}' for t in topics if self.node.count_publishers(t) == 0]
        if services:
            have = {s for s, _ in self.node.get_service_names_and_types()}
            out += [f'service {s}' for s in services if s not in have]
        return out

    # -- topics ------------------------------------------------------------------------
    def collect(self, msg_type: Any, topic: str, qos: Any = 10) -> 'queue.Queue[Any]':
        """Subscribe and return a queue that receives every message."""
        q: queue.Queue[Any] = queue.Queue()
        self.node.create_subscription(msg_type, topic, q.put, qos)
        return q

    def wait_for_message(self, msg_type: Any, topic: str, timeout: float = 10.0, qos: Any = 10,
                         predicate: Callable[[Any], bool] | None = None) -> Any:
        q = self.collect(msg_type, topic, qos)
        return self.next(q, timeout, topic, predicate)

    @staticmethod
    def next(q: 'queue.Queue[Any]', timeout: float, what: str = 'message',
             predicate: Callable[[Any], bool] | None = None) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise GraphError(f'no {what} within {timeout:.0f} s')
            try:
                msg = q.get(timeout=left)
            except queue.Empty:
                continue
            if predicate is None or predicate(msg):
                return msg

    def publisher(self, msg_type: Any, topic: str, qos: Any = 10) -> Any:
        return self.node.create_publisher(msg_type, topic, qos)

    def _resolved(self, topic: str) -> str:
        """``topic`` as this node resolves it (a table name is relative: isac_common.topics)."""
        return self.node.resolve_topic_name(topic)

    def _own_readers(self, topic: str) -> int:
        topic = self._resolved(topic)
        return sum(1 for s in self.node.subscriptions if s.topic_name == topic)

    def wait_for_subscribers(self, topic: str, count: int = 1, timeout: float = 10.0) -> None:
        """Until ``count`` readers of other nodes are matched on ``topic``: by every publisher this
        node has on it (the writer's own matching, ``get_subscription_count``), else by the graph
        cache.  The graph cache can know a reader before the writer has matched it, and a volatile
        message published in between is lost; this node's own readers are not counted."""
        deadline = time.monotonic() + timeout
        topic = self._resolved(topic)

        def matched() -> bool:
            own = self._own_readers(topic)
            pubs = [p for p in self.node.publishers if p.topic_name == topic]
            if pubs:
                return all(p.get_subscription_count() >= count + own for p in pubs)
            return self.node.count_subscribers(topic) >= count + own
        while not matched():
            if time.monotonic() > deadline:
                raise GraphError(f'fewer than {count} subscriber(s) matched on {topic} within {timeout:.0f} s')
            time.sleep(0.05)

    def wait_for_publishers(self, topic: str, count: int = 1, timeout: float = 15.0) -> None:
        """Until every subscription this node has on ``topic`` has matched ``count`` writers of other
        nodes (the reader's own matching, ``get_publisher_count``): a volatile message published
        before the match is lost, whatever the graph cache already lists."""
        deadline = time.monotonic() + timeout
        topic = self._resolved(topic)
        own = sum(1 for p in self.node.publishers if p.topic_name == topic)
        subs = [s for s in self.node.subscriptions if s.topic_name == topic]
        if not subs:
            raise GraphError(f'this node has no subscription on {topic}')
        while not all(s.get_publisher_count() >= count + own for s in subs):
            if time.monotonic() > deadline:
                raise GraphError(f'fewer than {count} publisher(s) matched on {topic} within {timeout:.0f} s')
            time.sleep(0.05)

    def wait_matched(self, pub: Any, count: int = 1, timeout: float = 15.0) -> None:
        """Until the publisher ``pub`` itself has matched ``count`` readers of other nodes."""
        deadline = time.monotonic() + timeout
        while pub.get_subscription_count() < count + self._own_readers(pub.topic_name):
            if time.monotonic() > deadline:
                raise GraphError(f'fewer than {count} reader(s) matched {pub.topic_name} within {timeout:.0f} s')
            time.sleep(0.05)

    def endpoints(self) -> set:
        """The publishers and subscriptions this node holds now (see ``destroy_endpoints_since``)."""
        return set(self.node.publishers) | set(self.node.subscriptions)

    def destroy_endpoints_since(self, before: set) -> None:
        """Destroy what a test created: a subscription left behind would count as a reader (and
        fill a queue) in later tests, a latched publisher would reach their subscribers."""
        for p in list(self.node.publishers):
            if p not in before:
                self.node.destroy_publisher(p)
        for s in list(self.node.subscriptions):
            if s not in before:
                self.node.destroy_subscription(s)

    # -- services ---------------------------------------------------------------------
    def call(self, srv_type: Any, name: str, request: Any, timeout: float = 30.0) -> Any:
        client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout):
                raise GraphError(f'service {name} not available within {timeout:.0f} s')
            future = client.call_async(request)
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            if not done.wait(timeout):
                raise GraphError(f'service {name} did not answer within {timeout:.0f} s')
            return future.result()
        finally:
            self.node.destroy_client(client)


def latched_qos() -> Any:
    """The mission's latched QoS (RELIABLE + TRANSIENT_LOCAL, depth 1)."""
    from isac_common.node_runtime import LATCHED_QOS
    return LATCHED_QOS


def python_cmd(script: Path | str, *args: str) -> list[str]:
    """Run a test-local helper script inside the workspace environment."""
    return [ISAC, 'exec', 'python', str(script), *args]
