"""``isac topic pub``: publish a message given as YAML, with ros2cli's syntax and output.

    isac topic pub TOPIC TYPE [YAML] [-r HZ] [-1/--once | -t N] [-w N] [--keep-alive S]
        [-p N] [-n NAME] [--qos-reliability ...] [--qos-durability transient_local] ...

``YAML`` fills the message (fields not given keep their defaults; default ``{}``), as
``ros2 topic pub`` reads it: a ``std_msgs/Header`` given as ``auto`` gets the current time
and an empty frame, a ``builtin_interfaces/Time`` given as ``now`` the current time. It
prints ``publisher: beginning loop`` then ``publishing #N: <message>`` (every ``-p`` th).
With ``--once`` / ``--times`` it first waits for ``-w`` matching subscriptions (default 1,
else 0), and at the end keeps the publisher alive ``--keep-alive`` seconds (default 0.1; a
latched ``--qos-durability transient_local`` message is served to late joiners meanwhile);
a reliable publisher also waits (up to 5 s, isac extension) until every matched reader
acknowledged the messages, so a reader that was matched receives them.
Default QoS: RELIABLE, VOLATILE, KEEP_LAST depth 1 (ros2cli's system default).
"""
from __future__ import annotations

import argparse
import time
from typing import Any

from isac_common.cliargs import USAGE_ERROR

from .common import CliError, add_namespace, normalize_name
from .msgyaml import TypeNotFound, YamlMismatch, get_interface, parse_yaml, set_message_fields

ACK_WAIT_S = 5.0
_RELIABILITY = ('system_default', 'reliable', 'best_effort')
_DURABILITY = ('system_default', 'transient_local', 'volatile')
_HISTORY = ('system_default', 'keep_last', 'keep_all')


def _positive(text: str) -> float:
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError(f'must be positive, not {text}')
    return v


def _non_negative_int(text: str) -> int:
    v = int(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f'must be >= 0, not {text}')
    return v


def add_parser(sub: Any) -> None:
    """Register ``pub`` on the ``isac topic`` subparsers."""
    p = sub.add_parser('pub', help='Publish a message to a topic')
    p.add_argument('topic_name', help="Name of the ROS topic to publish to (e.g. '/chatter')")
    p.add_argument('message_type', help="Type of the ROS message (e.g. 'std_msgs/msg/String')")
    p.add_argument('values', nargs='?', default='{}',
                   help='Values to fill the message with in YAML format (e.g. "data: Hello World"), '
                        'otherwise the message will be published with default values')
    p.add_argument('-r', '--rate', metavar='N', type=_positive, default=1.0,
                   help='Publishing rate in Hz (default: 1)')
    p.add_argument('-p', '--print', dest='print_nth', metavar='N', type=int, default=1,
                   help='Only print every N-th published message (default: 1; 0: never)')
    group = p.add_mutually_exclusive_group()
    group.add_argument('-1', '--once', action='store_true', help='Publish one message and exit')
    group.add_argument('-t', '--times', type=_non_negative_int, default=0,
                       help='Publish this number of times and then exit (default: 0, until Ctrl-C)')
    p.add_argument('-w', '--wait-matching-subscriptions', type=_non_negative_int, default=None, metavar='N',
                   help='Wait until finding the specified number of matching subscriptions. '
                        'Defaults to 1 when using "-1"/"--once"/"--times", otherwise defaults to 0.')
    p.add_argument('--keep-alive', metavar='S', type=float, default=0.1,
                   help='Keep publishing node alive for S seconds after the last msg (default: 0.1)')
    p.add_argument('-n', '--node-name', help='Name of the created publishing node (default: a hidden _isac_cli_pub_PID)')
    p.add_argument('--qos-reliability', choices=_RELIABILITY, default='reliable',
                   help='Quality of service reliability setting to publish with (default: reliable)')
    p.add_argument('--qos-durability', choices=_DURABILITY, default='volatile',
                   help='Quality of service durability setting to publish with '
                        '(transient_local: latched, late joiners get the last message; default: volatile)')
    p.add_argument('--qos-history', choices=_HISTORY, default='keep_last',
                   help='Quality of service history setting to publish with (default: keep_last)')
    p.add_argument('--qos-depth', type=int, default=1, metavar='N',
                   help='Queue size setting to publish with (default: 1)')
    add_namespace(p)


def _qos(args: argparse.Namespace) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    if args.qos_depth < 1:
        raise CliError(f'--qos-depth must be at least 1, not {args.qos_depth}', USAGE_ERROR)
    return QoSProfile(history=HistoryPolicy[args.qos_history.upper()], depth=args.qos_depth,
                      reliability=ReliabilityPolicy[args.qos_reliability.upper()],
                      durability=DurabilityPolicy[args.qos_durability.upper()])


def expand_auto(values: Any, cls: Any, now: Any) -> Any:
    """ros2cli's keywords: a Header field given as ``'auto'`` -> ``{stamp: now, frame_id: ''}``,
    a Time field given as ``'now'`` -> now; nested mappings and lists are walked."""
    from rosidl_parser import definition as d
    if not isinstance(values, dict):
        return values
    msg = cls()
    slot_types = dict(zip(msg.get_fields_and_field_types(), msg.SLOT_TYPES))
    stamp = {'sec': int(now.nanoseconds // 10**9), 'nanosec': int(now.nanoseconds % 10**9)}
    out = dict(values)
    for key, value in values.items():
        st = slot_types.get(key)
        if st is None:
            continue   # set_message_fields names the unknown field
        elem = st.value_type if isinstance(st, d.AbstractNestedType) else st
        if not isinstance(elem, d.NamespacedType):
            continue
        full = '/'.join(elem.namespaces + [elem.name])
        if full == 'std_msgs/msg/Header' and value == 'auto':
            out[key] = {'stamp': stamp, 'frame_id': ''}
        elif full == 'builtin_interfaces/msg/Time' and value == 'now':
            out[key] = dict(stamp)
        else:
            import importlib
            sub_cls = getattr(importlib.import_module('.'.join(elem.namespaces)), elem.name)
            if isinstance(value, list):
                out[key] = [expand_auto(v, sub_cls, now) for v in value]
            else:
                out[key] = expand_auto(value, sub_cls, now)
    return out


def run(args: argparse.Namespace, ros_args: list[str]) -> int:
    """The ``pub`` verb."""
    import rclpy
    from rclpy.duration import Duration
    from rclpy.qos import ReliabilityPolicy

    from .common import cli_node
    topic = normalize_name(args.topic_name, args.namespace)
    try:
        cls = get_interface(args.message_type, 'msg')
    except TypeNotFound as exc:
        raise CliError(str(exc), USAGE_ERROR) from None
    values = parse_yaml_values(args.values)
    qos = _qos(args)
    times = 1 if args.once else args.times
    wait_subs = args.wait_matching_subscriptions
    if wait_subs is None:
        wait_subs = 1 if times > 0 else 0
    node_ros_args = list(ros_args)
    if args.node_name:
        node_ros_args = (node_ros_args or ['--ros-args']) + ['-r', f'__node:={args.node_name}']
    with cli_node('pub', node_ros_args) as node:
        msg = cls()
        try:
            set_message_fields(msg, expand_auto(values, cls, node.get_clock().now()))
        except YamlMismatch as exc:
            raise CliError(f'Failed to populate field: {exc}', USAGE_ERROR) from None
        pub = node.create_publisher(cls, topic, qos)
        if wait_subs > 0:
            print(f'Waiting for at least {wait_subs} matching subscription(s)...', flush=True)
            while pub.get_subscription_count() < wait_subs and node.context.ok():
                rclpy.spin_once(node, timeout_sec=0.1)
        print('publisher: beginning loop', flush=True)
        period = 1.0 / args.rate
        count = 0
        next_t = time.monotonic()
        while (times == 0 or count < times) and node.context.ok():
            now = time.monotonic()
            if now < next_t:
                rclpy.spin_once(node, timeout_sec=min(0.1, next_t - now))
                continue
            next_t += period
            count += 1
            if args.print_nth and count % args.print_nth == 0:
                print('publishing #%d: %r\n' % (count, msg), flush=True)
            pub.publish(msg)
        deadline = time.monotonic() + max(args.keep_alive, 0.0)
        while time.monotonic() < deadline and node.context.ok():
            rclpy.spin_once(node, timeout_sec=min(0.1, max(0.0, deadline - time.monotonic())))
        if qos.reliability == ReliabilityPolicy.RELIABLE and pub.get_subscription_count() > 0:
            pub.wait_for_all_acked(Duration(seconds=ACK_WAIT_S))
    return 0


def parse_yaml_values(text: str) -> dict:
    try:
        values = parse_yaml(text)
    except YamlMismatch as exc:
        raise CliError(str(exc), USAGE_ERROR) from None
    if not isinstance(values, dict):
        raise CliError('The passed value needs to be a dictionary in YAML format', USAGE_ERROR)
    return values
