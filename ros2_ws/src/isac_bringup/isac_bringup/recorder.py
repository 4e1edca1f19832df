"""Recorder logic without rclpy: which topics to record, with which QoS, and the bag they
go to. ``recorder_node.py`` wires this to raw rclpy subscriptions.  Topic names here are fully
qualified: the table's relative names resolved in the recorder's namespace (the bag's names).

QoS per topic (the contract of isac_common.topics)
    - latched (``isac/scenario``, ``isac/plan/*``, ``uav/flight_status``): RELIABLE +
      TRANSIENT_LOCAL, so a recorder that starts late still receives the last message; the
      bag's ``offered_qos_profiles`` say depth 1, so a player re-latches them.  The reader
      itself keeps a deep queue: scenes and plan revisions come in bursts on latched topics, and
      a reader history of 1 overwrites a sample the executor has not taken yet.
    - ``/clock``: BEST_EFFORT (what rclpy's time source publishes and expects).
    - everything else: RELIABLE + VOLATILE with a deep queue (no drop under bursts).
    Topics found only through ``include_regex`` take the QoS their publishers offer.
"""
from __future__ import annotations

import re
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Optional, Sequence

from isac_common import topics, validation
from isac_common.topics import BEST_EFFORT, LATCHED, RELIABLE
from uav_dynamics_sim import vehicle_models

from isac_analysis.bag_io import BagWriter, make_qos



def mission_topics(namespace: str = topics.ROOT) -> dict[str, tuple[str, str]]:
    """The topic table of the contract (isac_common.topics) in ``namespace``: fully qualified
    name -> (type, QoS kind)."""
    return {topics.qualified(t.name, namespace): (t.msgtype, t.kind) for t in topics.MISSION_TOPICS}


# The table in the root namespace: the names of every bag recorded there.
MISSION_TOPICS: dict[str, tuple[str, str]] = mission_topics()
# Matched against a discovered name relative to the recorder's namespace, with a leading '/'
# (``/uav1/isac/x`` is ``/isac/x`` to a recorder in /uav1); names outside it never match.
DEFAULT_INCLUDE_REGEX = r'^/(isac|uav)/'
# Graph-internal topics never worth recording even if a regex matches them.
_NEVER = {'/rosout', '/parameter_events'}


@dataclass(frozen=True)
class TopicPlan:
    """One topic to subscribe: its type and QoS kind (latched / reliable / best_effort)."""

    topic: str
    msgtype: str
    kind: str

    def depth(self, deep: int) -> int:
        """The depth the bag says the topic's publishers offer: 1 for a latched topic (a player
        re-latches its last sample), ``deep`` otherwise.  The recorder's own readers are deep for
        every kind (recorder_node): a latched topic can carry bursts too."""
        return 1 if self.kind == LATCHED else deep


def kind_from_publishers(offers: Sequence[tuple[bool, bool]]) -> str:
    """QoS kind for a topic from its publishers' (reliable, transient_local) offers.

    Best effort if any publisher is best effort (a reliable reader would not match it);
    latched only if every publisher is transient_local (a transient_local reader does not
    match a volatile writer).
    """
    if not offers:
        return RELIABLE
    if not all(rel for rel, _ in offers):
        return BEST_EFFORT
    if all(tl for _, tl in offers):
        return LATCHED
    return RELIABLE


def wanted_names(names: Iterable[str], namespace: str = topics.ROOT) -> set[str]:
    """The fully qualified names of requested topics: a relative name (the table's) resolved in
    the recorder's ``namespace``, as rclpy resolves it."""
    return {topics.qualified(n, namespace) for n in names}


def initial_plans(names: Iterable[str], namespace: str = topics.ROOT) -> tuple[list[TopicPlan], list[str]]:
    """Plans for the requested topics (fully qualified) whose type the contract fixes in
    ``namespace``; the rest (returned second) wait for discovery to learn their type."""
    table = mission_topics(namespace)
    known, unknown = [], []
    for name in names:
        if name in table:
            msgtype, kind = table[name]
            known.append(TopicPlan(name, msgtype, kind))
        else:
            unknown.append(name)
    return known, unknown


def discovered_plans(graph: Iterable[tuple[str, Sequence[str]]], wanted: set[str],
                     include_regex: str, subscribed: set[str],
                     offers: Callable[[str], Sequence[tuple[bool, bool]]],
                     namespace: str = topics.ROOT) -> list[TopicPlan]:
    """New topics to subscribe from a graph snapshot ``[(name, [types])]``.

    A topic is wanted if it is named in ``wanted`` (fully qualified) or lies in ``namespace``
    and matches ``include_regex`` there (another graph's namespace is not ours to record); the
    type is the contract's for table topics, else the first type the graph reports; ``offers``
    maps a topic to its publishers' (reliable, transient_local) pairs.
    """
    pattern = re.compile(include_regex) if include_regex else None
    table = mission_topics(namespace)
    plans = []
    for name, types in graph:
        if name in subscribed or name in _NEVER or not types:
            continue
        inside = topics.relative(name, namespace)
        if name not in wanted and not (pattern and inside is not None and pattern.search('/' + inside.lstrip('/'))):
            continue
        if name in table:
            msgtype, kind = table[name]
        else:
            msgtype, kind = types[0], kind_from_publishers(offers(name))
        plans.append(TopicPlan(name, msgtype, kind))
    return plans


class Recorder:
    """Writes raw messages of planned topics into a :class:`BagWriter`, flushing it every
    ``flush_period_s`` so a SIGKILL loses at most that tail."""

    def __init__(self, writer: BagWriter, flush_period_s: float = 1.0) -> None:
        self.writer = writer
        self.flush_period_s = flush_period_s
        self.plans: dict[str, TopicPlan] = {}
        self._last_flush = time.monotonic()
        self._dirty = False

    def plan(self, plan: TopicPlan) -> None:
        """Register a topic we subscribed to (counted as 0 until its first message)."""
        self.plans[plan.topic] = plan
        self.writer.counts.setdefault(plan.topic, 0)

    def record(self, topic: str, t_ns: int, data: bytes) -> bool:
        """Write one message; the bag connection is added at the topic's first message.
        Returns True for that first message."""
        first = not self.writer.has_topic(topic)
        if first:
            plan = self.plans[topic]
            qos = make_qos(reliable=plan.kind != BEST_EFFORT, transient_local=plan.kind == LATCHED,
                           depth=plan.depth(1000))
            self.writer.add_topic(topic, plan.msgtype, [qos])
        self.writer.write(topic, t_ns, data)
        self._dirty = True
        return first

    def maybe_flush(self, force: bool = False) -> bool:
        """Flush if the period has passed (or ``force``) and something was written."""
        now = time.monotonic()
        if self._dirty and (force or now - self._last_flush >= self.flush_period_s):
            self.writer.flush()
            self._dirty = False
            self._last_flush = now
            return True
        return False

    @property
    def counts(self) -> dict[str, int]:
        return dict(sorted(self.writer.counts.items()))


def summary_line(counts: dict[str, int], bag: Path, storage: str, kept: bool) -> str:
    """The recorder's last line: total, per-topic counts and where the bag is."""
    total = sum(counts.values())
    recorded = {t: n for t, n in counts.items() if n}
    per_topic = ', '.join(f'{t}={n}' for t, n in sorted(recorded.items())) or 'none'
    where = f'into {bag} ({storage})' if kept else f'(no bag kept at {bag})'
    return f'recorder summary: {total} messages on {len(recorded)} topics {where}: {per_topic}'


def _control_profile(msg: Any) -> None:
    validation.control_profile(msg, models=vehicle_models.profile_sizes())


def _beams_schedule(msg: Any) -> None:
    for i, s in enumerate(msg.slots):
        validation.slot_beams(s, field=f'slots[{i}]')


# Mission topics (table names) whose validators need no scenario: refused content is not recorded.
CONTENT_CHECKS = {
    topics.ODOMETRY: validation.odometry_position,
    topics.BEAMFORMING: validation.slot_beams,
    topics.PLAN_BEAMFORMING: _beams_schedule,
    topics.PLAN_WAYPOINTS: validation.waypoints,
    topics.PLAN_CONTROL_PROFILE: _control_profile,
}


class LogTimes:
    """The log time of each recorded message [ns]: its receive time on the recorder's host, from the
    middleware's reception timestamp (system clock, ns since the Unix epoch; ``time.time_ns()`` without
    one), like ``ros2 bag record``; with ``use_sim_time`` the node's ROS clock (sim time from ``/clock``;
    0 before the first ``/clock``).  Log times never decrease along a topic, so that a reader (which
    orders by log time) sees the messages in the order they were delivered: a reliable topic delivers
    in order, but a sample repaired by a retransmission carries a later reception time than the
    samples after it (measured: a burst of 20 read back starting at the 5th)."""

    def __init__(self, sim_now_ns: Optional[Callable[[], int]] = None) -> None:
        self.sim_now_ns = sim_now_ns
        self._last: dict[str, int] = {}   # topic -> last log time [ns]

    def stamp(self, topic: str, info: Any) -> int:
        if self.sim_now_ns is not None:
            stamp = self.sim_now_ns()
        else:
            stamp = (info.get('received_timestamp', 0) if isinstance(info, dict) else 0) or time.time_ns()
        last = self._last.get(topic, -1)
        stamp = max(stamp, last + 1) if last >= 0 else stamp
        self._last[topic] = stamp
        return stamp


# Shutdown drain: stop once no message arrived for DRAIN_IDLE_S [s], at most DRAIN_TIMEOUT_S [s].
DRAIN_IDLE_S = 1.0
DRAIN_TIMEOUT_S = 25.0


def drain(spin_once: Callable[[], None], total: Callable[[], int], ok: Callable[[], bool]) -> None:
    """Take everything DDS already delivered (a loaded recorder runs seconds behind its publishers;
    their samples wait in our readers' queues): ``spin_once()`` until ``total()`` (messages recorded)
    stays the same for DRAIN_IDLE_S, at most DRAIN_TIMEOUT_S, while ``ok()``."""
    last_total, idle_since = -1, time.monotonic()
    drain_end = time.monotonic() + DRAIN_TIMEOUT_S
    while ok() and time.monotonic() < drain_end:
        spin_once()
        total_now = total()
        if total_now != last_total:
            last_total, idle_since = total_now, time.monotonic()
        elif time.monotonic() - idle_since > DRAIN_IDLE_S:
            break
