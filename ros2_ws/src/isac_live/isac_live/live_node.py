"""``isac_live live``: the running graph served to Foxglove over WebSocket (foxglove-sdk).

    ./isac run isac_live live --ros-args [-p port:=8765] [-p host:=127.0.0.1] [-p namespace:=/ns]
        [-p message_backlog_size:=1024] [-p queue_depth:=4096] [-p scene_period_s:=0.1]
    ./isac live [--domain N] [--namespace NS] [--port P]      (the same, attached to a running graph)
    ./isac mission --live [--port 8765]                         (one more process of the mission)

Thin wiring: one raw subscription (CDR bytes as the graph carries them) per product topic
(``isac_common.topics.PRODUCT_TOPICS``, under ``namespace``) with the topic's contract QoS; each
callback only hands the bytes to :class:`isac_live.server.LiveServer` (bounded, never blocks). The
channels, stamps and the drop counters: docs/CONTRACTS.md ("isac_live"). Port 0 takes a free port;
the port in use is printed on stdout as ``live: serving ws://HOST:PORT``.
"""
from __future__ import annotations

import os
import sys
from typing import Any

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.serialization import deserialize_message

from isac_common import topics
from isac_common.msgdefs import message_class
from isac_common.node_runtime import run_node
from isac_common.qos import qos_of_kind

from .server import LiveServer


def _say(text: str) -> None:
    print(text, flush=True)


class LiveNode(Node):
    def __init__(self) -> None:
        super().__init__('live')
        d = ParameterDescriptor
        self.declare_parameter('port', 8765, d(description='WebSocket port (0: a free one, printed)', read_only=True,
                                               integer_range=[IntegerRange(from_value=0, to_value=65535, step=1)]))
        self.declare_parameter('host', '127.0.0.1', d(description='address to listen on (0.0.0.0: every interface)',
                                                       read_only=True))
        self.declare_parameter('namespace', '', d(description="the graph's namespace ('' = its topics are at /)",
                                                  read_only=True))
        self.declare_parameter('message_backlog_size', 1024, d(
            description="foxglove-sdk's queue per client [messages]; a client that does not read loses the oldest",
            read_only=True, integer_range=[IntegerRange(from_value=1, to_value=1 << 20, step=1)]))
        self.declare_parameter('queue_depth', 4096, d(
            description='queue between the ROS callbacks and the forwarder [messages]; full: the oldest dropped',
            read_only=True, integer_range=[IntegerRange(from_value=1, to_value=1 << 20, step=1)]))
        self.declare_parameter('scene_period_s', 0.1, d(description='sim time between scene and path updates [s]',
                                                        read_only=True))
        self.declare_parameter('status_period_s', 1.0, d(description='wall time between /isac/live/status samples [s]',
                                                         read_only=True))
        p = lambda name: self.get_parameter(name).value   # noqa: E731
        # the graph's namespace: the parameter's, else the node's own (`isac mission --namespace`
        # starts it under the graph's namespace)
        try:
            ns = topics.normalize_namespace(str(p('namespace')) or self.get_namespace())
        except ValueError as exc:
            raise SystemExit(f'live: error: parameter namespace: {exc}') from None
        product = [(topics.qualified(t.name, ns), t.name, t.msgtype, t.kind) for t in topics.PRODUCT_TOPICS]
        self.types = {t.name: message_class(t.msgtype) for t in topics.PRODUCT_TOPICS}
        try:
            self.live = LiveServer(product, self.decode, _say, host=str(p('host')), port=int(p('port')),
                                   namespace=ns, message_backlog_size=int(p('message_backlog_size')),
                                   queue_depth=int(p('queue_depth')), scene_period_s=float(p('scene_period_s')),
                                   status_period_s=float(p('status_period_s')))
        except RuntimeError as exc:   # e.g. the port is taken
            raise SystemExit(f'live: error: cannot serve on {p("host")}:{p("port")}: {exc}') from None
        for served, _base, _type, kind in product:
            self.create_subscription(self.types[_base], served, lambda raw, s=served: self.live.put(s, raw),
                                     qos_of_kind(kind), raw=True)
        _say(f'live: serving ws://{p("host")}:{self.live.port} ({len(product)} topics of the graph'
             f'{" under " + ns if ns != topics.ROOT else ""} and the live channels)')

    def decode(self, base: str, raw: bytes) -> Any:
        return deserialize_message(raw, self.types[base])

    def on_shutdown(self) -> None:
        self.live.close(timeout=3.0)


def main(args: list[str] | None = None) -> None:
    made: list[LiveNode] = []

    def factory() -> LiveNode:
        made.append(LiveNode())
        return made[-1]

    run_node(factory, args=sys.argv if args is None else args)
    if made and not made[0].live.stopped:
        # the SDK's exit hook would wait for the stalled client as its stop did: leave now
        sys.stdout.flush()
        os._exit(0)


if __name__ == '__main__':
    main()
