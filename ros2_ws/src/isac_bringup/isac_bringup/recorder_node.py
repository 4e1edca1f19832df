"""``isac_bringup recorder``: records the mission topics into a rosbag2 bag.

    ./isac run isac_bringup recorder --ros-args -p output:=runs/x/bag [-p storage:=sqlite3]
        [-p topics:="['isac/scenario', ...]"] [-p include_regex:='^/(isac|uav)/']
        [-p flush_period_s:=1.0] [-p discovery_period_s:=0.5] [-p use_sim_time:=false]

Parameters
    output (string, required): bag directory; must not exist yet.
    storage: ``mcap`` (default) or ``sqlite3``.
    topics: topics to record (default: the contract table of isac_common.topics). A relative
        name is resolved in the node's namespace (``-r __ns:=/uav1``: ``/uav1/isac/scenario``),
        as the bag then names it.
        Table topics are subscribed at start with the contract's type and QoS; other names
        are subscribed once discovery sees their type.
    include_regex: also record any discovered topic of the node's namespace whose name there
        (``/isac/x`` for ``/uav1/isac/x`` in ``/uav1``) matches it (default ``^/(isac|uav)/``;
        empty string turns it off).
    discovery_period_s: how often the graph is polled for new topics.
    flush_period_s: how often the bag is made durable on disk.
    queue_depth: history depth of every subscription (latched ones too).
    max_message_bytes: larger messages are dropped (limit; logged once per topic).
    max_topics: at most this many topics are recorded (limit: a graph that creates topics
        without end cannot make the recorder subscribe without end).
    check_messages: drop messages whose bytes do not deserialize as the topic's type
        (default true: a hostile publisher's garbage would make the bag unreadable).
    provenance (string): a provenance request file (``isac mission`` writes OUT/provenance.yaml:
        the record and the files to attach; :mod:`isac_bringup.provenance`). Default '': the
        recorder's own record (commit, dirty flag, command line, package versions). Stored as
        the MCAP metadata record ``isac.provenance`` and attachments (sqlite3: files beside the
        .db3, named in metadata.yaml) and in metadata.yaml's ``custom_data``.
    check_content: also drop mission messages that fail their validator
        (isac_common.validation: NaN odometry, beams of the wrong size or with NaN,
        unflyable plans), so the bag stays analysable (default true).

Messages are recorded as the serialized bytes DDS delivered (raw subscriptions; no
deserialise/serialise round trip), with the full definitions of their types in the bag.

Timestamps: each message is stamped with its **receive time** on the recorder's host,
taken from the middleware's reception timestamp (system clock, ns since the Unix epoch),
like ``ros2 bag record``, raised where needed so that log times never decrease along a topic
(readers order by log time; a retransmitted sample carries a later reception time than the
samples delivered after it). With ``use_sim_time:=true`` it is stamped with the node's ROS
clock instead, i.e. sim time from ``/clock`` (messages received before the first
``/clock`` are then stamped 0). Message header stamps are left as published (the mission
nodes stamp in sim time, t = 1 s at plan start).

Stopping: SIGINT, SIGTERM and SIGHUP make the spin loop return and the bag is closed
normally (metadata.yaml, MCAP summary). So does the death of the parent process (Linux
PR_SET_PDEATHSIG, plus a parent-pid check) and the end of the ROS context. Other nodes
crashing is harmless: their topics simply go quiet. A SIGKILL of the recorder leaves the
flushed part only (at most ``flush_period_s`` of data lost): a storage file without
metadata.yaml (MCAP: no summary or footer), which readers refuse; rebuild it with
``./isac exec python -m isac_bringup.bag_io repair BAG``.

At the end it logs the count of every topic and prints one summary line to stdout. If
nothing was recorded the bag directory is removed and the exit code is 1; exit 2 is a
bad parameter (e.g. an existing ``output``).
"""
from __future__ import annotations

import os
import shutil
import signal
import sys
import time
from importlib import import_module
from pathlib import Path
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from isac_common import topics, validation
from uav_dynamics_sim import vehicle_models
from rclpy.signals import SignalHandlerOptions

from .bag_io import STORAGES, Attachment, BagError, BagWriter, ensure_type
from .recorder import (BEST_EFFORT, DEFAULT_INCLUDE_REGEX, LATCHED, Recorder, TopicPlan, discovered_plans,
                       initial_plans, summary_line, wanted_names)


def _beams_schedule(msg: Any) -> None:
    for i, s in enumerate(msg.slots):
        validation.slot_beams(s, field=f'slots[{i}]')


def _control_profile(msg: Any) -> None:
    validation.control_profile(msg, models=vehicle_models.profile_sizes())


# Mission topics (table names) whose validators need no scenario: refused content is not recorded.
_CONTENT_CHECKS = {
    topics.ODOMETRY: validation.odometry_position,
    topics.BEAMFORMING: validation.slot_beams,
    topics.PLAN_BEAMFORMING: _beams_schedule,
    topics.PLAN_WAYPOINTS: validation.waypoints,
    topics.PLAN_CONTROL_PROFILE: _control_profile,
}


def _msg_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Name``."""
    pkg, _, name = msgtype.split('/')
    return getattr(import_module(f'{pkg}.msg'), name)


def _qos(plan: TopicPlan, depth: int) -> QoSProfile:
    return QoSProfile(
        # deep for every kind, latched too: a latched topic's burst (scenes, plan revisions)
        # would overwrite samples in a reader history of 1 while the executor is busy
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if plan.kind == BEST_EFFORT else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if plan.kind == LATCHED else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """Raw subscriptions feeding a :class:`Recorder`; discovery and flush on timers."""

    def __init__(self, context: Any = None) -> None:
        super().__init__('recorder', context=context)
        d = ParameterDescriptor
        self.declare_parameter('output', '', d(description='bag directory (must not exist)', read_only=True))
        self.declare_parameter('storage', 'mcap', d(description='mcap or sqlite3', read_only=True))
        self.declare_parameter('topics', [t.name for t in topics.MISSION_TOPICS], d(
            description='topics to record (relative names: in the node namespace)', read_only=True))
        self.declare_parameter('include_regex', DEFAULT_INCLUDE_REGEX,
                               d(description='also record discovered topics matching this', read_only=True))
        self.declare_parameter('discovery_period_s', 0.5, d(description='graph poll period [s]'))
        self.declare_parameter('flush_period_s', 1.0, d(description='bag flush period [s]'))
        self.declare_parameter('queue_depth', 1000, d(description='history depth of every subscription'))
        self.declare_parameter('max_message_bytes', 64 * 1024 * 1024, d(
            description='limit: larger messages are dropped (logged once per topic)', read_only=True))
        self.declare_parameter('max_topics', 256, d(
            description='limit: topics recorded at most (further topics are not subscribed)', read_only=True))
        self.declare_parameter('check_messages', True, d(
            description='drop messages whose bytes do not deserialize as the topic type', read_only=True))
        self.declare_parameter('check_content', True, d(
            description='drop mission messages that fail their validator (NaN, wrong sizes, unflyable plans)',
            read_only=True))
        self.declare_parameter('provenance', '', d(
            description="provenance request file (record + files to attach); '': the recorder's own record",
            read_only=True))
        p = self.get_parameter
        self.provenance_file = str(p('provenance').value)
        self.output = Path(p('output').value) if p('output').value else None
        self.storage = str(p('storage').value)
        self.namespace = self.get_namespace()   # the graph's: `isac mission --namespace` starts us in it
        self.wanted = wanted_names(p('topics').value, self.namespace)
        self.content_checks = {topics.qualified(name, self.namespace): check
                               for name, check in _CONTENT_CHECKS.items()}
        self.include_regex = str(p('include_regex').value)
        self.depth = int(p('queue_depth').value)
        self.flush_period = float(p('flush_period_s').value)
        self.discovery_period = float(p('discovery_period_s').value)
        self.use_sim_time = bool(p('use_sim_time').value)
        self._last_stamp: dict[str, int] = {}   # topic -> last log time [ns]
        self.max_bytes = int(p('max_message_bytes').value)
        self.max_topics = int(p('max_topics').value)
        self.check_messages = bool(p('check_messages').value)
        self.check_content = bool(p('check_content').value)
        self.recorder: Recorder | None = None
        self._subs: dict[str, Any] = {}
        from isac_common.validation import DropLog
        self.drops = DropLog(self.get_logger())

    def validate(self) -> None:
        """Raise BagError (a one-line message) for parameters we cannot record with."""
        if self.output is None:
            raise BagError('parameter output (bag directory) is required: -p output:=DIR')
        if self.storage not in STORAGES:
            raise BagError(f'parameter storage is {self.storage!r}; use one of {", ".join(STORAGES)}')
        if self.flush_period <= 0 or self.discovery_period <= 0 or self.depth < 1:
            raise BagError('flush_period_s, discovery_period_s and queue_depth must be positive')
        if self.max_bytes < 1 or self.max_topics < 1:
            raise BagError('max_message_bytes and max_topics must be positive')

    def start(self, writer: BagWriter) -> None:
        """Subscribe the table topics now, the rest on discovery; start the timers."""
        self.recorder = Recorder(writer, self.flush_period)
        known, _pending = initial_plans(sorted(self.wanted), self.namespace)
        for plan in known:
            self._subscribe(plan)
        self.discover()
        self.create_timer(self.discovery_period, self.discover)
        self.create_timer(min(self.flush_period, 0.5), self.recorder.maybe_flush)

    def _subscribe(self, plan: TopicPlan) -> None:
        if sum(1 for s in self._subs.values() if s is not None) >= self.max_topics:
            self.drops.drop('(topics)', f'not recording {plan.topic}: {self.max_topics} topics already '
                                        '(limit max_topics)')
            self._subs[plan.topic] = None
            return
        try:
            cls = _msg_class(plan.msgtype)
            if not ensure_type(self.recorder.writer.typestore, plan.msgtype):
                raise BagError(f'no message definition for {plan.msgtype}')
        except (ImportError, AttributeError, ValueError, BagError) as exc:
            self.get_logger().warning(f'not recording {plan.topic} ({plan.msgtype}): {exc}')
            self._subs[plan.topic] = None  # do not retry every discovery round
            return
        self.recorder.plan(plan)
        topic = plan.topic

        def on_message(data: bytes, info: Any) -> None:
            if len(data) > self.max_bytes:
                self.drops.drop(topic, f'{len(data)} bytes, over the limit max_message_bytes = {self.max_bytes}')
                return
            if self.check_messages:
                try:
                    msg = deserialize_message(data, cls)
                except Exception as exc:  # noqa: BLE001 - rmw raises RMWError (or TypeError) on bad CDR
                    self.drops.drop(topic, f'bytes do not deserialize as {plan.msgtype} ({type(exc).__name__})')
                    return
                check = self.content_checks.get(topic) if self.check_content else None
                if check is not None and self.drops.admit(topic, check, msg) is validation.DROPPED:
                    return
            if self.recorder.record(topic, self._stamp(topic, info), data):
                self.get_logger().info(f'first message on {topic}')

        self._subs[topic] = self.create_subscription(cls, topic, on_message, _qos(plan, self.depth), raw=True)
        self.get_logger().debug(f'subscribed {topic} [{plan.msgtype}] ({plan.kind})')

    def _stamp(self, topic: str, info: Any) -> int:
        if self.use_sim_time:
            stamp = self.get_clock().now().nanoseconds
        else:
            stamp = (info.get('received_timestamp', 0) if isinstance(info, dict) else 0) or time.time_ns()
        # Log times never decrease along a topic, so that a reader (which orders by log time)
        # sees the messages in the order they were delivered: a reliable topic delivers in
        # order, but a sample repaired by a retransmission carries a later reception time than
        # the samples after it (measured: a burst of 20 read back starting at the 5th).
        last = self._last_stamp.get(topic, -1)
        stamp = max(stamp, last + 1) if last >= 0 else stamp
        self._last_stamp[topic] = stamp
        return stamp

    def discover(self) -> None:
        """Subscribe topics that appeared since the last poll."""
        def offers(topic: str) -> list[tuple[bool, bool]]:
            return [(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
                     i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)
                    for i in self.get_publishers_info_by_topic(topic)]
        for plan in discovered_plans(self.get_topic_names_and_types(), self.wanted, self.include_regex,
                                     set(self._subs), offers, self.namespace):
            self._subscribe(plan)
            self.get_logger().info(f'recording discovered topic {plan.topic} [{plan.msgtype}]')


def bag_provenance(request_file: str, namespace: str = topics.ROOT
                   ) -> tuple[dict[str, dict[str, str]], list[Attachment]]:
    """The metadata record and attachments of the bag (isac_bringup.provenance); the record names
    the recorder's ``namespace``, in which the bag's topic names are qualified (analysis reads it)."""
    import shlex
    from . import provenance
    if request_file:
        record, files = provenance.read_request(Path(request_file))
    else:
        record, files = provenance.base_record(shlex.join(sys.argv)), []
    record[provenance.NAMESPACE] = namespace
    return {provenance.RECORD: record}, [Attachment(name, data, media) for name, data, media in files]


class _Stop:
    """Set by signal handlers and the parent watch; the spin loop polls it."""

    def __init__(self) -> None:
        self.reason = ''

    def __call__(self, signum: int, _frame: Any = None) -> None:
        self.reason = self.reason or signal.Signals(signum).name


def _die_with_parent() -> None:
    """Ask Linux to send SIGTERM when our parent dies (best effort elsewhere; it replaces the
    SIGKILL a mission arms for its nodes, so that the bag is closed)."""
    from isac_bringup.lifeline import die_with_parent
    die_with_parent(signal.SIGTERM)


# Shutdown drain: stop once no message arrived for DRAIN_IDLE_S [s], at most DRAIN_TIMEOUT_S [s].
DRAIN_IDLE_S = 1.0
DRAIN_TIMEOUT_S = 25.0


def main(args: list[str] | None = None) -> int:
    """Entry point of ``recorder``; returns (and exits with) 0 on a clean stop."""
    stop = _Stop()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, stop)
    _die_with_parent()
    parent = os.getppid()
    # Our own handlers: rclpy's would shut the context down under the spin loop and we
    # want to close the bag inside its with-block first.
    rclpy.init(args=sys.argv if args is None else args, signal_handler_options=SignalHandlerOptions.NO)
    node = RecorderNode()
    log = node.get_logger()
    code = 0
    kept = False
    writer: BagWriter | None = None
    try:
        node.validate()
        metadata, attachments = bag_provenance(node.provenance_file, node.namespace)
        writer = BagWriter(node.output, node.storage, metadata=metadata, attachments=attachments)
    except (BagError, ValueError) as exc:
        log.error(str(exc))
        print(f'recorder: error: {exc}', file=sys.stderr)
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    with writer:
        try:
            node.start(writer)
            log.info(f'recorder ready: recording {len(node.recorder.plans)} topics into '
                     f'{node.output} ({node.storage})')
            while not stop.reason and rclpy.ok():
                executor.spin_once(timeout_sec=0.1)
                if os.getppid() != parent:
                    stop.reason = 'parent exited'
            # Drain: take everything DDS already delivered (a loaded recorder runs seconds behind
            # its publishers; their samples wait in our readers' queues) until the queues stay
            # empty for DRAIN_IDLE_S, at most DRAIN_TIMEOUT_S.
            last_total, idle_since = -1, time.monotonic()
            drain_end = time.monotonic() + DRAIN_TIMEOUT_S
            while rclpy.ok() and time.monotonic() < drain_end:
                executor.spin_once(timeout_sec=0.02)
                total_now = sum(node.recorder.counts.values()) if node.recorder else 0
                if total_now != last_total:
                    last_total, idle_since = total_now, time.monotonic()
                elif time.monotonic() - idle_since > DRAIN_IDLE_S:
                    break
        except Exception as exc:  # noqa: BLE001 - keep the bag: leave the with-block normally
            log.error(f'recorder failed: {type(exc).__name__}: {exc}; closing the bag')
            code = 1
        counts = node.recorder.counts if node.recorder else {}
        log.info(f'stopping ({stop.reason or "context shut down"}); messages per topic:')
        for topic, n in counts.items():
            log.info(f'  {topic}: {n}')
    # The with-block closed the bag (metadata.yaml + MCAP summary) at this point.
    total = sum(counts.values())
    if total == 0:
        # An empty bag must not look like a recording.
        shutil.rmtree(node.output, ignore_errors=True)
        log.error(f'no messages recorded; removed {node.output}')
        code = code or 1
    else:
        kept = True
    print(summary_line(counts, node.output, node.storage, kept), flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
