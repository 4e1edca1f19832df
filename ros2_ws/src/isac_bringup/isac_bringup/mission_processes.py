"""The mission graph's processes: the nodes and their executables, a node process with its log
(:class:`Child`), the entry script's graph-watching node (:class:`Watcher`) and the domain-conflict
check (:func:`graph_conflicts`)."""
from __future__ import annotations

import collections
import math
import os
import signal
import subprocess
import threading
from pathlib import Path
from typing import Any, Optional

from isac_common import topics
from isac_common.qos import qos_for, qos_of_kind
from isac_common.simtime import plan_time

from .lifeline import preexec_die_with_parent


WATCHER_NODE = 'isac_mission'     # the entry script's own node (:class:`Watcher`)
NODES = ('recorder', 'isac_beamformer', 'sensing_monitor', 'visualizer', 'isac_world', 'plant', 'planner')
EXECUTABLES = {
    'recorder': ('isac_bringup', 'recorder'),
    'isac_beamformer': ('isac_beamformer', 'beamformer'),
    'sensing_monitor': ('isac_beamformer', 'sensing_monitor'),
    'visualizer': ('isac_bringup', 'visualizer'),   # /isac/markers (RViz/Foxglove), recorded
    'isac_world': ('isac_world', 'world'),          # ground truth of the users and their reports
    'plant': ('uav_dynamics_sim', 'plant'),
    'planner': ('isac_planner', 'planner'),
    'live': ('isac_live', 'live'),   # --live: the graph served to Foxglove (isac_bringup.live)
}


def node_name(name: str, namespace: str = topics.ROOT) -> str:
    """The fully qualified name of the mission's node ``name`` in ``namespace`` (``/uav1/plant``)."""
    return topics.qualified(name, namespace)


def graph_conflicts(node_names: list[str], ours: tuple[str, ...], started: set[str]) -> list[str]:
    """Fully qualified names of the mission's nodes that another graph in the same ROS domain also
    uses: a node of ``ours`` seen twice once this mission has started it, or seen at all before it
    has.  ``node_names``, ``ours`` and ``started`` are fully qualified (namespace + name): a graph
    under another namespace is no conflict, its topics are its own."""
    counts = collections.Counter(node_names)
    return sorted(n for n in ours if counts[n] > (1 if n in started else 0))


def install_prefix() -> Path:
    from ament_index_python.packages import get_package_prefix
    return Path(get_package_prefix('isac_bringup')).parent


class Child:
    """A node process whose output goes to OUT/logs/NAME.log; the last lines are kept.

    In a session of its own (a terminal's Ctrl-C reaches the mission, which stops the nodes in
    order), and killed by the kernel if the mission dies without stopping it
    (``lifeline.preexec_die_with_parent``: SIGKILL; the recorder re-arms SIGTERM for itself so
    that its bag is closed). Construct it from the mission's main thread (the kernel ties that
    signal to the thread that forked)."""

    def __init__(self, name: str, cmd: list[str], log_path: Path, env: dict[str, str]) -> None:
        self.name = name
        self.tail: collections.deque[str] = collections.deque(maxlen=40)
        self.log = open(log_path, 'w', buffering=1)
        self.popen = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                      bufsize=1, env=env, start_new_session=True,
                                      preexec_fn=preexec_die_with_parent(signal.SIGKILL))
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self) -> None:
        for line in self.popen.stdout:
            self.log.write(line)
            self.tail.append(line.rstrip('\n'))
        self.popen.stdout.close()

    def poll(self) -> Optional[int]:
        return self.popen.poll()

    def stop(self, sigint_timeout: float = 10.0) -> int:
        for sig, wait in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.popen.poll() is not None:
                break
            try:
                self.popen.send_signal(sig) if sig != signal.SIGKILL else os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        self.thread.join(2.0)
        self.log.close()
        return self.popen.returncode


class Watcher:
    """A graph-watching node of the entry script: discovery, progress and the flight status."""

    def __init__(self, namespace: str = topics.ROOT) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from isac_msgs.msg import BeamPatternGain, CommRates, FlightStatus, PlannerStatus
        from rosgraph_msgs.msg import Clock
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=[], signal_handler_options=rclpy.SignalHandlerOptions.NO)
        # in the graph's namespace: the table's relative names resolve to the graph's topics
        self.node = rclpy.create_node(WATCHER_NODE, namespace=namespace, context=self.context)
        self.status: Any = None
        self.flight: Any = None
        self.sim_time = 0.0
        self.events: collections.deque = collections.deque()
        self.node.create_subscription(PlannerStatus, topics.PLANNER_STATUS, self._on_status, qos_for(topics.PLANNER_STATUS))
        self.node.create_subscription(FlightStatus, topics.FLIGHT_STATUS, self._on_flight, qos_for(topics.FLIGHT_STATUS))
        self.node.create_subscription(Clock, topics.CLOCK, self._on_clock, qos_for(topics.CLOCK))
        # the sensing monitor's progress: plan time of its latest gain and rate samples
        self.monitor_t = {topics.BEAM_PATTERN_GAIN: -math.inf, topics.COMM_RATES: -math.inf}
        for msgtype, topic in ((BeamPatternGain, topics.BEAM_PATTERN_GAIN), (CommRates, topics.COMM_RATES)):
            self.node.create_subscription(msgtype, topic, lambda m, tp=topic: self._on_monitor(tp, m),
                                          qos_for(topic))
        # the visualizer's progress: plan time of its latest scene (latched /isac/markers)
        from visualization_msgs.msg import MarkerArray
        self.markers_t = -math.inf
        self.node.create_subscription(MarkerArray, topics.MARKERS, self._on_markers, qos_of_kind(topics.LATCHED))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self._stop:
                    return
                raise

    def _on_status(self, m: Any) -> None:
        self.status = m
        self.events.append(('status', m))

    def _on_flight(self, m: Any) -> None:
        self.flight = m
        self.events.append(('flight', m))

    def _on_clock(self, m: Any) -> None:
        self.sim_time = plan_time(m.clock)

    def _on_monitor(self, topic: str, m: Any) -> None:
        self.monitor_t[topic] = max(self.monitor_t[topic], plan_time(m.header.stamp))

    def _on_markers(self, m: Any) -> None:
        if m.markers:
            self.markers_t = max(self.markers_t, plan_time(m.markers[0].header.stamp))

    def monitor_caught_up(self, t_end: float) -> bool:
        """True once the sensing monitor has published gains and rates up to plan time t_end."""
        return all(t >= t_end - 1e-6 for t in self.monitor_t.values())

    def nodes(self) -> set[str]:
        """Fully qualified names of the nodes discovered in the domain."""
        return set(self.node.get_fully_qualified_node_names())

    def close(self) -> None:
        self._stop = True
        self.thread.join(2.0)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)
