"""``isac topic list|echo|hz|info|type``: ``ros2 topic`` verbs over rclpy's graph API.

    isac topic list [-t] [-c] [--include-hidden-topics]
    isac topic echo TOPIC [TYPE] [--once] [--field a.b] [--qos-durability transient_local] ...
    isac topic hz TOPIC [--window N] [--wall-time]
    isac topic info TOPIC [-v]
    isac topic type TOPIC
    isac topic pub TOPIC TYPE [YAML] [--once | -r HZ] [--qos-durability transient_local]   (module pub)

Output as ros2cli prints it (YAML messages separated by ``---``; ``average rate: ...``
lines every second; ``Type:`` / ``Publisher count:`` ...). ``hz`` times arrivals with the
CLI node's clock, which is the wall clock (system time) unless ``--ros-args -p
use_sim_time:=true`` is given.
"""
from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from typing import Any

from isac_common.cliargs import ArgumentParser

from .common import (CliError, add_namespace, add_qos_arguments, add_spin_time, choose_qos, cli_node,
                     is_hidden_name, normalize_name, run_verb, spin_for, split_ros_args, type_of_topic, wait_for_graph,
                     wait_for_topic_type, print_names_and_types)
from . import pub
from .msgyaml import TypeNotFound, YamlMismatch, get_field, get_interface, message_to_yaml, value_to_text

PROG = 'isac topic'
DEFAULT_TRUNCATE_LENGTH = 128
DEFAULT_WINDOW_SIZE = 10000


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog=PROG, description='Various topic related sub-commands '
                                '(ros2 topic); append --ros-args ... for rclpy.')
    sub = p.add_subparsers(dest='verb', metavar='VERB', required=True)

    ls = sub.add_parser('list', help='Output a list of available topics')
    ls.add_argument('-t', '--show-types', action='store_true', help='Additionally show the topic type')
    ls.add_argument('-c', '--count-topics', action='store_true', help='Only display the number of topics')
    ls.add_argument('--include-hidden-topics', action='store_true', help='Consider hidden topics as well')
    add_spin_time(ls)

    echo = sub.add_parser('echo', help='Output messages from a topic')
    echo.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/uav/odometry'; relative: in --namespace)")
    echo.add_argument('message_type', nargs='?', help="Type of the ROS message (e.g. 'nav_msgs/msg/Odometry')")
    echo.add_argument('--once', action='store_true', help='Print the first message received and then exit')
    echo.add_argument('--field', default=None, help="Echo a selected field of a message; '.' selects sub-fields (default: the whole message)")
    echo.add_argument('--full-length', '-f', action='store_true',
                      help="Output all elements of arrays, bytes and strings longer than --truncate-length")
    echo.add_argument('--truncate-length', '-l', type=int, default=DEFAULT_TRUNCATE_LENGTH,
                      help='The length to truncate arrays, bytes, and strings to (default: %(default)s)')
    echo.add_argument('--no-arr', action='store_true', help="Don't print array fields of messages")
    echo.add_argument('--no-str', action='store_true', help="Don't print string fields of messages")
    echo.add_argument('--flow-style', action='store_true', help='Print collections in flow style')
    echo.add_argument('--timeout', type=float, default=None, metavar='S',
                      help='(isac extension) give up after S seconds without the requested message(s) '
                           '(default: wait until Ctrl-C)')
    add_qos_arguments(echo, 'subscription')
    add_namespace(echo)
    add_spin_time(echo, 5.0)

    hz = sub.add_parser('hz', help='Print the average receiving rate to screen')
    hz.add_argument('topic_name', help="Name of the ROS topic to listen to (e.g. '/uav/odometry'; relative: in --namespace)")
    hz.add_argument('--window', '-w', dest='window_size', type=int, default=DEFAULT_WINDOW_SIZE,
                    help='window size, in # of messages, for calculating rate (default: %(default)s)')
    hz.add_argument('--wall-time', action='store_true',
                    help='calculate the rate with the wall clock (the default here unless use_sim_time)')
    hz.add_argument('--duration', type=float, default=None, metavar='S',
                    help='(isac extension) stop after S seconds of measuring (default: until Ctrl-C)')
    add_qos_arguments(hz, 'subscription')
    add_namespace(hz)
    add_spin_time(hz, 5.0)

    info = sub.add_parser('info', help='Print information about a topic')
    info.add_argument('topic_name', help="Name of the ROS topic to get info (e.g. '/uav/odometry'; relative: in --namespace)")
    info.add_argument('-v', '--verbose', action='store_true',
                      help='Prints detailed information like the node name, node namespace, '
                           'topic type, GUID and QoS profile of the publishers and subscribers')
    add_namespace(info)
    add_spin_time(info, 5.0)

    typ = sub.add_parser('type', help='Print a topic\'s type')
    typ.add_argument('topic_name')
    add_namespace(typ)
    add_spin_time(typ, 5.0)
    pub.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(own)
    verbs = {'list': _list, 'echo': _echo, 'hz': _hz, 'info': _info, 'type': _type, 'pub': pub.run}
    return run_verb(f'{PROG} {args.verb}', lambda: verbs[args.verb](args, ros_args))


# --------------------------------------------------------------------------- list / type
def _list(args: argparse.Namespace, ros_args: list[str]) -> int:
    with cli_node('topic', ros_args) as node:
        wait_for_graph(node, args.spin_time)
        topics = sorted((n, t) for n, t in node.get_topic_names_and_types()
                        if args.include_hidden_topics or not is_hidden_name(n))
    return print_names_and_types(topics, args.count_topics, args.show_types)


def _known_topic_types(node: Any, topic: str, spin_time: float) -> list[str]:
    """The types of ``topic`` once discovery shows it (up to ``spin_time``), else 'Unknown topic'."""
    wait_for_graph(node, spin_time, until=lambda: bool(type_of_topic(node, topic)))
    types = type_of_topic(node, topic)
    if not types:
        raise CliError(f'Unknown topic {topic!r}')
    return types


def _type(args: argparse.Namespace, ros_args: list[str]) -> int:
    topic = normalize_name(args.topic_name, args.namespace)
    with cli_node('topic', ros_args) as node:
        types = _known_topic_types(node, topic, args.spin_time)
    for t in types:
        print(t)
    return 0


# --------------------------------------------------------------------------- echo
def _message_class(node: Any, topic: str, given: str | None, spin_time: float) -> Any:
    name = given or wait_for_topic_type(node, topic, spin_time)
    try:
        return get_interface(name, 'msg')
    except TypeNotFound as exc:
        raise CliError(str(exc)) from None


def _echo(args: argparse.Namespace, ros_args: list[str]) -> int:
    import rclpy
    topic = normalize_name(args.topic_name, args.namespace)
    truncate = None if args.full_length else args.truncate_length
    if truncate is not None and truncate < 0:
        raise CliError('--truncate-length must be non-negative')
    with cli_node('echo', ros_args) as node:
        cls = _message_class(node, topic, args.message_type, args.spin_time)
        # The type may be known from a subscriber alone: wait for a publisher before the QoS
        # adapts, or a latched topic would be read VOLATILE and show nothing.
        wait_for_graph(node, args.spin_time, until=lambda: bool(node.get_publishers_info_by_topic(topic)))
        qos = choose_qos(node, topic, args)
        done = threading.Event()
        failure: list[str] = []

        def on_message(msg: Any) -> None:
            if done.is_set():
                return
            try:
                if args.field:
                    text = value_to_text(get_field(msg, args.field), truncate_length=truncate,
                                         no_arr=args.no_arr, no_str=args.no_str, flow_style=args.flow_style)
                else:
                    text = message_to_yaml(msg, truncate_length=truncate, no_arr=args.no_arr,
                                           no_str=args.no_str, flow_style=args.flow_style).rstrip('\n')
            except YamlMismatch as exc:
                failure.append(str(exc))
                done.set()
                return
            print(text, '---', sep='\n', flush=True)
            if args.once:
                done.set()

        node.create_subscription(cls, topic, on_message, qos)
        deadline = None if args.timeout is None else time.monotonic() + args.timeout
        while not done.is_set() and node.context.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
            if deadline is not None and time.monotonic() > deadline:
                raise CliError(f'no message on {topic} within {args.timeout:g} s')
        if failure:
            raise CliError(failure[0])
    return 0


# --------------------------------------------------------------------------- hz
class RateMeter:
    """Inter-arrival statistics over a sliding window (ros2 topic hz's arithmetic)."""

    def __init__(self, window: int) -> None:
        self.window = window
        self.last_ns: int | None = None
        self.deltas: list[int] = []
        self.lock = threading.Lock()

    def tick(self, now_ns: int) -> None:
        with self.lock:
            if self.last_ns is not None and now_ns >= self.last_ns:
                self.deltas.append(now_ns - self.last_ns)
                if len(self.deltas) > self.window:
                    del self.deltas[0]
            elif self.last_ns is not None and now_ns < self.last_ns:
                self.deltas.clear()  # time went backwards (sim time reset)
            self.last_ns = now_ns

    def stats(self) -> tuple[float, float, float, float, int] | None:
        """(rate Hz, min s, max s, std dev s, window) or None before two messages."""
        with self.lock:
            d = list(self.deltas)
        if not d:
            return None
        n = len(d)
        mean = sum(d) / n
        std = math.sqrt(sum((x - mean) ** 2 for x in d) / n)
        return (1e9 / mean if mean > 0 else 0.0, min(d) * 1e-9, max(d) * 1e-9, std * 1e-9, n)


def format_rate(stats: tuple[float, float, float, float, int]) -> str:
    rate, lo, hi, std, n = stats
    return 'average rate: %.3f\n\tmin: %.3fs max: %.3fs std dev: %.5fs window: %s' % (rate, lo, hi, std, n)


def _hz(args: argparse.Namespace, ros_args: list[str]) -> int:
    import rclpy
    from rclpy.clock import Clock, ClockType
    if args.window_size < 1:
        raise CliError('--window must be a positive integer')
    topic = normalize_name(args.topic_name, args.namespace)
    with cli_node('hz', ros_args) as node:
        cls = _message_class(node, topic, None, args.spin_time)
        wait_for_graph(node, args.spin_time, until=lambda: bool(node.get_publishers_info_by_topic(topic)))
        meter = RateMeter(args.window_size)
        clock = Clock(clock_type=ClockType.SYSTEM_TIME) if args.wall_time else node.get_clock()
        # QoS adapted to the publishers (reliable ones are not thinned by a slow reader);
        # raw: no deserialisation cost in the measurement.
        node.create_subscription(cls, topic, lambda _m: meter.tick(clock.now().nanoseconds),
                                 choose_qos(node, topic, args, default_depth=100), raw=True)
        start = time.monotonic()
        next_print = None
        printed_ns = None   # print only when messages came since the last line (as ros2cli)
        while node.context.ok():
            rclpy.spin_once(node, timeout_sec=0.05)
            now = time.monotonic()
            if meter.last_ns is not None and next_print is None:
                next_print = now + 1.0
            if next_print is not None and now >= next_print:
                stats = meter.stats()
                if stats and meter.last_ns != printed_ns:
                    print(format_rate(stats), flush=True)
                    printed_ns = meter.last_ns
                next_print = now + 1.0
            if args.duration is not None and now - start >= args.duration:
                stats = meter.stats()
                if stats is None:
                    raise CliError(f'fewer than two messages on {topic} in {args.duration:g} s')
                print(format_rate(stats), flush=True)
                break
    return 0


# --------------------------------------------------------------------------- info
def _info(args: argparse.Namespace, ros_args: list[str]) -> int:
    topic = normalize_name(args.topic_name, args.namespace)
    with cli_node('topic', ros_args) as node:
        types = _known_topic_types(node, topic, args.spin_time)
        # The first endpoint found gives the type; the other participants' endpoints (and
        # their QoS) may still be on their way: wait until the counts hold still for 1 s.
        deadline = time.monotonic() + max(args.spin_time, 2.0)
        counts, since = None, time.monotonic()
        while time.monotonic() < deadline:
            now_counts = (node.count_publishers(topic), node.count_subscribers(topic))
            if now_counts != counts:
                counts, since = now_counts, time.monotonic()
            elif time.monotonic() - since >= 1.0:
                break
            spin_for(node, 0.05)
        end = '\n\n' if args.verbose else '\n'
        pubs = node.get_publishers_info_by_topic(topic)
        subs = [s for s in node.get_subscriptions_info_by_topic(topic)
                if s.node_name != node.get_name()]
        print(f'Type: {", ".join(types)}', end=end)
        print(f'Publisher count: {len(pubs)}', end=end)
        if args.verbose:
            for info in pubs:
                print(info, end=end)
        print(f'Subscription count: {len(subs)}', end=end)
        if args.verbose:
            for info in subs:
                print(info, end=end)
    return 0


if __name__ == '__main__':
    sys.exit(main())
