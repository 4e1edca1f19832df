"""``isac_bringup recorder``: records the mission topics into a rosbag2 bag.

    ./isac run isac_bringup recorder --ros-args -p output:=runs/x/bag [-p storage:=sqlite3]
        [-p topics:="['isac/scenario', ...]"] [-p include_regex:='^/(isac|uav)/']
        [-p flush_period_s:=1.0] [-p discovery_period_s:=0.5] [-p use_sim_time:=false]

Parameters: :mod:`isac_bringup.recorder_params`. Which topics, their QoS and the bag:
:mod:`isac_bringup.recorder`. Messages are recorded as the serialized bytes DDS delivered (raw
subscriptions; no deserialise/serialise round trip), with the full definitions of their types in
the bag, each stamped with its receive time (``recorder.LogTimes``; message header stamps are left
as published: the mission nodes stamp in sim time, t = 1 s at plan start).

Stopping, the summary line and the exit codes: :mod:`isac_bringup.recorder_runtime`.
"""
from __future__ import annotations

import sys
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message

from isac_common import topics, validation
from isac_common.msgdefs import message_class
from isac_common.node_runtime import declare
from isac_common.qos import reader_qos

from isac_analysis.bag_io import BagError, BagWriter, ensure_type
from .recorder import CONTENT_CHECKS, LogTimes, Recorder, TopicPlan, discovered_plans, initial_plans, wanted_names
from .recorder_params import RecorderSettings, parameters
from .recorder_runtime import run_recorder


class RecorderNode(Node):
    """Raw subscriptions feeding a :class:`Recorder`; discovery and flush on timers."""

    def __init__(self, context: Any = None) -> None:
        super().__init__('recorder', context=context)
        self.cfg = cfg = RecorderSettings.from_params(declare(self, parameters()))
        self.namespace = self.get_namespace()   # the graph's: `isac mission --namespace` starts us in it
        self.wanted = wanted_names(cfg.topics, self.namespace)
        self.content_checks = {topics.qualified(name, self.namespace): check for name, check in CONTENT_CHECKS.items()}
        self.log_times = LogTimes((lambda: self.get_clock().now().nanoseconds) if cfg.use_sim_time else None)
        self.recorder: Recorder | None = None
        self._subs: dict[str, Any] = {}
        self.drops = validation.DropLog(self.get_logger())

    def start(self, writer: BagWriter) -> None:
        """Subscribe the table topics now, the rest on discovery; start the timers."""
        self.recorder = Recorder(writer, self.cfg.flush_period)
        known, _pending = initial_plans(sorted(self.wanted), self.namespace)
        for plan in known:
            self._subscribe(plan)
        self.discover()
        self.create_timer(self.cfg.discovery_period, self.discover)
        self.create_timer(min(self.cfg.flush_period, 0.5), self.recorder.maybe_flush)

    def _subscribe(self, plan: TopicPlan) -> None:
        cfg, topic = self.cfg, plan.topic
        if sum(1 for s in self._subs.values() if s is not None) >= cfg.max_topics:
            self.drops.drop('(topics)', f'not recording {topic}: {cfg.max_topics} topics already (limit max_topics)')
            self._subs[topic] = None
            return
        try:
            cls = message_class(plan.msgtype)
            if not ensure_type(self.recorder.writer.typestore, plan.msgtype):
                raise BagError(f'no message definition for {plan.msgtype}')
        except (ImportError, AttributeError, ValueError, BagError) as exc:
            self.get_logger().warning(f'not recording {topic} ({plan.msgtype}): {exc}')
            self._subs[topic] = None  # do not retry every discovery round
            return
        self.recorder.plan(plan)
        check = self.content_checks.get(topic) if cfg.check_content else None

        def on_message(data: bytes, info: Any) -> None:
            if len(data) > cfg.max_bytes:
                self.drops.drop(topic, f'{len(data)} bytes, over the limit max_message_bytes = {cfg.max_bytes}')
                return
            if cfg.check_messages:
                try:
                    msg = deserialize_message(data, cls)
                except Exception as exc:  # noqa: BLE001 - rmw raises RMWError (or TypeError) on bad CDR
                    self.drops.drop(topic, f'bytes do not deserialize as {plan.msgtype} ({type(exc).__name__})')
                    return
                if check is not None and self.drops.admit(topic, check, msg) is validation.DROPPED:
                    return
            if self.recorder.record(topic, self.log_times.stamp(topic, info), data):
                self.get_logger().info(f'first message on {topic}')

        self._subs[topic] = self.create_subscription(cls, topic, on_message, reader_qos(plan.kind, cfg.depth), raw=True)
        self.get_logger().debug(f'subscribed {topic} [{plan.msgtype}] ({plan.kind})')

    def discover(self) -> None:
        """Subscribe topics that appeared since the last poll."""
        def offers(topic: str) -> list[tuple[bool, bool]]:
            return [(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE,
                     i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)
                    for i in self.get_publishers_info_by_topic(topic)]
        for plan in discovered_plans(self.get_topic_names_and_types(), self.wanted, self.cfg.include_regex,
                                     set(self._subs), offers, self.namespace):
            self._subscribe(plan)
            self.get_logger().info(f'recording discovered topic {plan.topic} [{plan.msgtype}]')


def main(args: list[str] | None = None) -> int:
    """Entry point of ``recorder``; returns (and exits with) 0 on a clean stop (recorder_runtime)."""
    return run_recorder(RecorderNode, args)


if __name__ == '__main__':
    sys.exit(main())
