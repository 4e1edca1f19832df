"""The live view's Foxglove WebSocket server (foxglove-sdk) and its bounded forwarding; no rclpy.

The graph is never held up by a viewer:

- the ROS callbacks only :meth:`LiveServer.put` the raw CDR bytes into the :class:`Outbox`, a bounded
  FIFO (``queue_depth``) that drops its oldest item when full and counts it (``outbox_dropped``);
- the forwarder thread serves each message on its ROS 2 channel and converts those the scene needs
  (:class:`isac_live.conversions.LiveView`); ``Channel.log`` never waits for a client: foxglove-sdk
  queues each client's messages in a bounded queue of ``message_backlog_size`` and, when a client
  does not read, drops its oldest queued message (a client whose control-plane queue fills is
  disconnected).  The SDK exposes no count of those drops; it logs ``outbox for client ADDR full``
  (Python logger ``foxglove.websocket.connected_client.send_lossy``, throttled by the SDK to one
  report per 30 s per process): :class:`OverflowReports` counts these reports (``client_overflows``,
  > 0 once a client has lost messages).

Counters (``status()``, served on ``/isac/live/status`` every ``status_period_s`` and logged when
the server stops): received, served (per channel too), outbox_dropped, client_overflows,
bad_messages (inputs that did not convert: skipped), clients (connected ones with a subscription).
"""
from __future__ import annotations

import collections
import json
import logging
import threading
import time
from typing import Any, Callable

import foxglove
from foxglove.channels import FrameTransformChannel, SceneUpdateChannel

from isac_common import topics

from .conversions import (PLANNER_PROGRESS_SCHEMA, SENSING_MARGIN_SCHEMA, STATUS_SCHEMA, LiveView,
                          json_schema, ros2_schema)

SDK_OVERFLOW_LOGGER = 'foxglove.websocket.connected_client.send_lossy'
SDK_OVERFLOW_TEXT = 'outbox for client'


class Outbox:
    """Bounded FIFO: :meth:`put` never blocks (the oldest item goes when full, counted),
    :meth:`take` waits up to ``timeout`` for items and returns all of them."""

    def __init__(self, depth: int) -> None:
        self.items: collections.deque = collections.deque(maxlen=max(1, int(depth)))
        self.cond = threading.Condition()
        self.dropped = 0

    def put(self, item: Any) -> None:
        with self.cond:
            if len(self.items) == self.items.maxlen:
                self.dropped += 1          # deque(maxlen) discards the oldest on append
            self.items.append(item)
            self.cond.notify()

    def take(self, timeout: float) -> list:
        with self.cond:
            if not self.items:
                self.cond.wait(timeout)
            out = list(self.items)
            self.items.clear()
            return out


class OverflowReports(logging.Handler):
    """Counts foxglove-sdk's reports of a client whose outbox is full (messages dropped)."""

    def __init__(self) -> None:
        super().__init__(level=logging.INFO)
        self.count = 0

    def emit(self, record: logging.LogRecord) -> None:
        if record.getMessage().startswith(SDK_OVERFLOW_TEXT):
            self.count += 1


def setup_sdk_logging(say: Callable[[str], None]) -> OverflowReports:
    """Route the SDK's log (Rust tracing) to Python logging at INFO: the overflow reports are
    counted, every record is passed to ``say``. Call before the server starts."""
    reports = OverflowReports()

    class _Say(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            say(f'foxglove: {record.getMessage()}')

    root = logging.getLogger('foxglove')
    root.setLevel(logging.INFO)
    root.propagate = False
    root.addHandler(_Say(level=logging.INFO))
    logging.getLogger(SDK_OVERFLOW_LOGGER).addHandler(reports)
    foxglove.set_log_level('INFO')
    return reports


class _Listener:
    """foxglove ServerListener: subscriptions tell which clients are there and trigger the replay
    of latched state (the SDK keeps no last message for late joiners)."""

    def __init__(self, server: 'LiveServer') -> None:
        self.server = server

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.server.subscribed(int(client.id), str(channel.topic), True)

    def on_unsubscribe(self, client: Any, channel: Any) -> None:
        self.server.subscribed(int(client.id), str(channel.topic), False)


class LiveServer:
    """Serves ``product`` topics (``[(served name, base topic name, msgtype, qos kind)]``) with
    their ROS 2 schemas and the derived channels of :class:`LiveView`.  ``decode(base topic, raw)``
    turns CDR bytes into a message (the node supplies rclpy's deserializer)."""

    def __init__(self, product: list[tuple[str, str, str, str]], decode: Callable[[str, bytes], Any],
                 say: Callable[[str], None], *, host: str = '127.0.0.1', port: int = 8765,
                 namespace: str = '', message_backlog_size: int = 1024, queue_depth: int = 4096,
                 scene_period_s: float = 0.1, status_period_s: float = 1.0) -> None:
        self.decode, self.say = decode, say
        self.status_period_s = float(status_period_s)
        self.reports = setup_sdk_logging(say)
        self.outbox = Outbox(queue_depth)
        self.view = LiveView(scene_period_s=scene_period_s)
        self.inputs = frozenset(self.view.inputs())
        self.base = {served: base for served, base, _, _ in product}
        self.latched = {served for served, _, _, kind in product if kind == topics.LATCHED}
        self.last_raw: dict[str, bytes] = {}
        self.raw = {served: foxglove.Channel(served, schema=ros2_schema(msgtype), message_encoding='cdr')
                    for served, _, msgtype, _ in product}
        ns = topics.normalize_namespace(namespace or topics.ROOT)
        self.derived_name = {t: topics.qualified(t, ns) for t in (topics.LIVE_SCENE, topics.LIVE_PATHS, topics.LIVE_TF,
                                                topics.LIVE_PLANNER_PROGRESS, topics.LIVE_SENSING_MARGIN,
                                                topics.LIVE_STATUS)}
        d = self.derived_name
        self.derived: dict[str, Any] = {
            topics.LIVE_SCENE: SceneUpdateChannel(d[topics.LIVE_SCENE]),
            topics.LIVE_PATHS: SceneUpdateChannel(d[topics.LIVE_PATHS]),
            topics.LIVE_TF: FrameTransformChannel(d[topics.LIVE_TF]),
            topics.LIVE_PLANNER_PROGRESS: foxglove.Channel(d[topics.LIVE_PLANNER_PROGRESS], message_encoding='json',
                                                           schema=json_schema(PLANNER_PROGRESS_SCHEMA)),
            topics.LIVE_SENSING_MARGIN: foxglove.Channel(d[topics.LIVE_SENSING_MARGIN], message_encoding='json',
                                                         schema=json_schema(SENSING_MARGIN_SCHEMA)),
            topics.LIVE_STATUS: foxglove.Channel(d[topics.LIVE_STATUS], message_encoding='json',
                                                 schema=json_schema(STATUS_SCHEMA)),
        }
        self.by_served_derived = {v: k for k, v in d.items()}
        self.received = 0
        self.served: collections.Counter = collections.Counter()
        self.bad_messages = 0
        self.client_channels: dict[int, set[str]] = {}
        self.lock = threading.Lock()
        self.server = foxglove.start_server(name='isac_live', host=host, port=int(port),
                                            server_listener=_Listener(self),
                                            message_backlog_size=int(message_backlog_size))
        self.port = int(self.server.port)
        self._stop = threading.Event()
        self.stopped = False
        self.thread = threading.Thread(target=self._run, name='live-forwarder', daemon=True)
        self.thread.start()

    # -- inputs (any thread; never block) ----------------------------------------------------
    def put(self, served: str, raw: bytes) -> None:
        self.outbox.put(('msg', served, bytes(raw)))

    def subscribed(self, client: int, served: str, on: bool) -> None:
        with self.lock:
            chans = self.client_channels.setdefault(client, set())
            (chans.add if on else chans.discard)(served)
            if not chans:
                del self.client_channels[client]
        if on:
            self.outbox.put(('replay', served, b''))

    # -- the forwarder ------------------------------------------------------------------------
    def _run(self) -> None:
        next_status = time.monotonic() + self.status_period_s
        while not self._stop.is_set():
            for kind, served, raw in self.outbox.take(timeout=0.2):
                if kind == 'msg':
                    self._forward(served, raw)
                else:
                    self._replay(served)
            if time.monotonic() >= next_status:
                next_status = time.monotonic() + self.status_period_s
                self._log_derived(topics.LIVE_STATUS, self.status())

    def _forward(self, served: str, raw: bytes) -> None:
        self.received += 1
        self.raw[served].log(raw)
        self.served[served] += 1
        if served in self.latched:
            self.last_raw[served] = raw
        base = self.base[served]
        if base not in self.inputs:
            return
        try:
            derived = self.view.on_message(base, self.decode(base, raw))
        except Exception as exc:   # a bad message is skipped, the view goes on
            self.bad_messages += 1
            if self.bad_messages <= 5 or self.bad_messages % 100 == 0:
                self.say(f'warning: skipped a message on {served} ({self.bad_messages} so far): {exc}')
            return
        for channel, msg in derived:
            self._log_derived(channel, msg)

    def _log_derived(self, channel: str, msg: Any) -> None:
        self.derived[channel].log(msg)
        self.served[self.derived_name[channel]] += 1

    def _replay(self, served: str) -> None:
        """The last latched message (raw) or derived state to a channel just subscribed (the
        other clients on it get it again: it is state, not a stream)."""
        if served in self.last_raw:
            self.raw[served].log(self.last_raw[served])
        channel = self.by_served_derived.get(served)
        if channel in (topics.LIVE_SCENE, topics.LIVE_PATHS) and channel in self.view.latest:
            self.derived[channel].log(self.view.latest[channel])

    # -- status ---------------------------------------------------------------------------------
    def status(self) -> dict:
        with self.lock:
            clients = len(self.client_channels)
        return {'received': self.received, 'served': int(sum(self.served.values())),
                'outbox_dropped': self.outbox.dropped, 'client_overflows': self.reports.count,
                'bad_messages': self.bad_messages, 'clients': clients,
                'served_by_channel': dict(sorted(self.served.items()))}

    def close(self, timeout: float = 5.0) -> dict:
        """Stop forwarding, log the final counters, stop the server. A client that does not read
        can hold the SDK's stop (its close frame waits for the socket): the stop is given
        ``timeout`` s in a thread of its own, then abandoned (``self.stopped`` False)."""
        self._stop.set()
        self.thread.join(timeout)
        final = self.status()
        self.say(f'live status {json.dumps(final)}')
        stopper = threading.Thread(target=self.server.stop, name='live-stop', daemon=True)
        stopper.start()
        stopper.join(timeout)
        self.stopped = not stopper.is_alive()
        if not self.stopped:
            self.say(f'live: the WebSocket server did not stop within {timeout:g} s (a client not reading); '
                     'leaving it to the process exit')
        return final
