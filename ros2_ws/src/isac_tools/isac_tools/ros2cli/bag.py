"""``isac bag info|play``: ``ros2 bag`` verbs on rosbag2 bags, with the rosbags library.

    isac bag info BAG          (BAG: bag directory, its .mcap/.db3 file, or a mission folder)
    isac bag play BAG [--rate R] [--topics T ...] [--exclude-topics T ...] [--loop] [--delay S]
    isac bag record [-o DIR] [-s mcap|sqlite3] (TOPIC ... | -a | -e REGEX)   (module record)

``info`` prints rosbag2's table (``Files:``, ``Bag size:``, ... ``Topic information:``)
from the bag's ``metadata.yaml``. ``play`` republishes the recorded serialized messages
unchanged (raw CDR) with the recorded relative timing divided by ``--rate``; every
topic is published with the QoS its recorder was offered (``offered_qos_profiles``):
topics that were latched (all offers TRANSIENT_LOCAL) are played RELIABLE +
TRANSIENT_LOCAL depth 1, so nodes that start late still get the last message.
Before the first message it waits for discovery (``--spin-time``) so that subscribers
already running are matched (``--wait-for-subscribers N`` makes that deterministic), and at the end it waits until reliable subscribers have
acknowledged everything (``--wait-for-all-acked``), so a recorder gets every message.
"""
from __future__ import annotations

import argparse
import datetime
import sys
import time
from pathlib import Path
from typing import Any, Callable

import yaml

from isac_common.cliargs import USAGE_ERROR, ArgumentParser

from .common import CliError, cli_node, run_verb, spin_for, split_ros_args, wait_for_graph
from . import record
from .msgyaml import TypeNotFound, get_interface

PROG = 'isac bag'


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog=PROG, description='Various rosbag related sub-commands (ros2 bag)')
    sub = p.add_subparsers(dest='verb', metavar='VERB', required=True)
    info = sub.add_parser('info', help='Print information about a bag to the screen')
    info.add_argument('bag_path', type=Path,
                      help='Bag to open: its directory, its .mcap/.db3 file, or a mission output directory')
    play = sub.add_parser('play', help='Play back ROS data from a bag')
    play.add_argument('bag_path', type=Path,
                      help='Bag to open: its directory, its .mcap/.db3 file, or a mission output directory')
    play.add_argument('-r', '--rate', type=float, default=1.0, help='Rate at which to play back messages')
    play.add_argument('--topics', nargs='+', default=None, metavar='TOPIC', help='Topics to replay (default: all)')
    play.add_argument('--exclude-topics', nargs='+', default=(), metavar='TOPIC',
                      help='Topics not to replay (default: none)')
    play.add_argument('-l', '--loop', action='store_true', help='Enable loop playback')
    play.add_argument('-d', '--delay', type=float, default=0.0, help='Sleep S seconds before play (each loop)')
    play.add_argument('--spin-time', type=float, default=1.0, metavar='S',
                      help='(isac extension) seconds of discovery before the first message, so running '
                           'subscribers are matched (default: %(default)s)')
    play.add_argument('--wait-for-subscribers', type=int, default=0, metavar='N',
                      help='(isac extension) before playing, wait until every played topic has at '
                           'least N matched subscribers (e.g. your recorder or nodes; Ctrl-C to give up)')
    play.add_argument('--wait-for-all-acked', type=int, default=5000, metavar='MS',
                      help='wait up to MS milliseconds at the end until reliable subscribers '
                           'acknowledged every message (default here: %(default)s; -1: forever; 0: no wait)')
    record.add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(own)
    verbs = {'info': _info, 'play': _play, 'record': record.run}
    return run_verb(f'{PROG} {args.verb}', lambda: verbs[args.verb](args, ros_args))


# --------------------------------------------------------------------------- info
def _check(bag: Path) -> dict[str, Any]:
    from isac_analysis.bag_io import BagError, check_bag
    try:
        check_bag(bag)
    except BagError as exc:
        raise CliError(str(exc), USAGE_ERROR) from None
    try:
        meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise CliError(f'{bag}/metadata.yaml is not rosbag2 metadata: {exc}', USAGE_ERROR) from None
    return meta


def format_size(n: int) -> str:
    """rosbag2's size format: B without decimals, then KiB/MiB/GiB/TiB with one."""
    size, units, i = float(n), ['B', 'KiB', 'MiB', 'GiB', 'TiB'], 0
    while size >= 1024 and i < 4:
        size /= 1024
        i += 1
    return f'{size:.0f} {units[i]}' if i == 0 else f'{size:.1f} {units[i]}'


def _seconds(ns: int) -> str:
    return f'{ns // 10**9}.{(ns // 10**6) % 1000:03d}'


def format_time_point(ns: int) -> str:
    """``Mon dd YYYY HH:MM:SS.mmm (secs.mmm)`` in local time, as rosbag2 prints it."""
    t = datetime.datetime.fromtimestamp(ns // 10**9)
    day = f'{t.day:2d}'
    return f'{t.strftime("%b")} {day} {t.year} {t.strftime("%H:%M:%S")}.{(ns // 10**6) % 1000:03d} ({_seconds(ns)})'


def format_info(bag: Path, meta: dict[str, Any]) -> str:
    """The ``ros2 bag info`` table of a bag's metadata."""
    pad = ' ' * 19
    files = list(meta.get('relative_file_paths') or [])
    size = sum(p.stat().st_size for p in bag.iterdir() if p.is_file())
    start = int(meta['starting_time']['nanoseconds_since_epoch'])
    duration = int(meta['duration']['nanoseconds'])
    lines = ['', 'Files:             ' + (files[0] if files else '')]
    lines += [pad + f for f in files[1:]]
    lines += [f'Bag size:          {format_size(size)}',
              f'Storage id:        {meta.get("storage_identifier", "")}',
              f'ROS Distro:        {meta.get("ros_distro") or "unknown"}',
              f'Duration:          {_seconds(duration)}s',
              f'Start:             {format_time_point(start)}',
              f'End:               {format_time_point(start + duration)}',
              f'Messages:          {meta.get("message_count", 0)}']
    topics = meta.get('topics_with_message_count') or []
    rows = [f'Topic: {t["topic_metadata"]["name"]} | Type: {t["topic_metadata"]["type"]} | '
            f'Count: {t["message_count"]} | Serialization Format: '
            f'{t["topic_metadata"].get("serialization_format", "cdr")}' for t in topics]
    lines.append('Topic information: ' + (rows[0] if rows else ''))
    lines += [pad + r for r in rows[1:]]
    lines += ['Service:           0', 'Service information: ']
    return '\n'.join(lines)


def _info(args: argparse.Namespace, _ros_args: list[str]) -> int:
    from isac_analysis.bag_io import bag_directory
    bag = bag_directory(args.bag_path)
    print(format_info(bag, _check(bag)))
    return 0


# --------------------------------------------------------------------------- play
def playback_qos(offers: list[Any], history_depth: int = 1000) -> Any:
    """rclpy QoS for republishing from the recorder's offered profiles (rosbags Qos):
    reliable unless any offer was best effort; transient_local (depth 1, latched) only if
    every offer was; otherwise a deep KEEP_LAST history so bursts are not dropped."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosbags.interfaces import QosDurability, QosReliability
    best_effort = any(q.reliability == QosReliability.BEST_EFFORT for q in offers)
    latched = bool(offers) and all(q.durability == QosDurability.TRANSIENT_LOCAL for q in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1 if latched else history_depth,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def _play(args: argparse.Namespace, ros_args: list[str]) -> int:
    from rclpy.duration import Duration
    from rclpy.qos import ReliabilityPolicy

    from isac_analysis.bag_io import BagError, open_reader
    if not args.rate > 0:
        raise CliError(f'--rate must be positive, not {args.rate:g}', USAGE_ERROR)
    from isac_analysis.bag_io import bag_directory
    args.bag_path = bag_directory(args.bag_path)
    _check(args.bag_path)
    try:
        reader = open_reader(args.bag_path)
    except BagError as exc:
        raise CliError(str(exc)) from None
    try:
        in_bag = {c.topic for c in reader.connections}
        wanted = set(args.topics) if args.topics is not None else set(in_bag)
        missing = sorted(wanted - in_bag)
        if args.topics is not None and missing and not (wanted & in_bag):
            raise CliError(f'none of the topics {", ".join(missing)} is in the bag '
                           f'(it has: {", ".join(sorted(in_bag))})')
        wanted -= set(args.exclude_topics)
        conns = [c for c in reader.connections if c.topic in wanted]
        if not conns:
            raise CliError('no topics left to play')
        for t in missing:
            print(f'{PROG} play: warning: topic {t} is not in the bag', file=sys.stderr)
        with cli_node('player', ros_args) as node:
            pubs: dict[int, Any] = {}
            by_topic: dict[str, Any] = {}
            for c in conns:
                if c.topic in by_topic:  # several connections of one topic share a publisher
                    pubs[c.id] = by_topic[c.topic]
                    continue
                try:
                    cls = get_interface(c.msgtype, 'msg')
                except TypeNotFound as exc:
                    print(f'{PROG} play: warning: not playing {c.topic}: {exc}', file=sys.stderr)
                    continue
                offers = list(getattr(c.ext, 'offered_qos_profiles', []) or [])
                pubs[c.id] = by_topic[c.topic] = node.create_publisher(cls, c.topic, playback_qos(offers))
            if not pubs:
                raise CliError('no topic of the bag has a message type installed here')
            _await_subscribers(node, by_topic, args.spin_time, args.wait_for_subscribers)
            counts = {t: 0 for t in by_topic}
            wall0 = time.monotonic()
            while True:
                if args.delay > 0:
                    time.sleep(args.delay)
                _play_once(reader, [c for c in conns if c.id in pubs], pubs, counts, args.rate)
                if not args.loop:
                    break
            if args.wait_for_all_acked != 0:
                timeout = Duration(seconds=-1) if args.wait_for_all_acked < 0 else \
                    Duration(nanoseconds=args.wait_for_all_acked * 10**6)
                for topic, pub in by_topic.items():
                    if pub.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                        if not pub.wait_for_all_acked(timeout):
                            print(f'{PROG} play: warning: not every message on {topic} was '
                                  f'acknowledged within {args.wait_for_all_acked} ms', file=sys.stderr)
            print(f'played {sum(counts.values())} messages on {len(counts)} topics in '
                  f'{time.monotonic() - wall0:.3f} s (rate {args.rate:g})', flush=True)
    finally:
        reader.close()
    return 0


def _await_subscribers(node: Any, pubs: dict[str, Any], spin_time: float, at_least: int) -> None:
    """Discovery before the first message: let the graph settle, then wait (bounded) until
    each publisher is matched with every subscriber the graph shows on its topic; with
    ``at_least`` > 0, wait (unbounded) until every topic has that many matched readers.

    The graph wait is a heuristic (a participant that starts at the same moment may not
    be in the graph yet); ``--wait-for-subscribers`` is the deterministic form.
    """
    wait_for_graph(node, spin_time, settle=0.3)
    deadline = time.monotonic() + max(2.0, spin_time)

    def matched() -> bool:
        return all(pub.get_subscription_count() >= node.count_subscribers(topic)
                   for topic, pub in pubs.items())
    while not matched() and time.monotonic() < deadline:
        spin_for(node, 0.05)
    if at_least > 0:
        def short() -> list[str]:
            return [t for t, p in pubs.items() if p.get_subscription_count() < at_least]
        if short():
            print(f'waiting for {at_least} subscriber(s) on {len(short())} topic(s)...', flush=True)
        while short() and node.context.ok():
            spin_for(node, 0.05)


def _play_once(reader: Any, conns: list[Any], pubs: dict[int, Any], counts: dict[str, int],
               rate: float, clock: Callable[[], float] = time.monotonic,
               sleep: Callable[[float], None] = time.sleep) -> None:
    """One pass over the bag in timestamp order, sleeping to keep relative timing / rate
    (``clock`` / ``sleep``: the time source, injected by the test of the schedule)."""
    start_wall = clock()
    first_ns = None
    for conn, stamp, raw in reader.messages(connections=conns):
        if first_ns is None:
            first_ns = stamp
        target = start_wall + (stamp - first_ns) * 1e-9 / rate
        delay = target - clock()
        if delay > 0:
            sleep(delay)
        pubs[conn.id].publish(bytes(raw))
        counts[conn.topic] += 1


if __name__ == '__main__':
    sys.exit(main())
