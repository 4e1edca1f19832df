"""``isac bag record``: the project's recorder (``isac_bringup recorder``) behind ros2bag's syntax.

    isac bag record [-o DIR] [-s mcap|sqlite3] [--use-sim-time] (TOPIC ... | -a | -e REGEX)

Records the named topics, every topic (``-a``) or those matching ``-e``, into a rosbag2 bag
(MCAP by default; ``-o`` defaults to ``rosbag2_YYYY_MM_DD-HH_MM_SS`` as ros2bag names it).
Ctrl-C (SIGINT), SIGTERM or SIGHUP stops it and closes the bag (metadata.yaml, MCAP summary),
then it prints one ``recorder summary: ...`` line; ``isac bag info DIR`` shows the counts.
What the recorder does (raw bytes as delivered, full type definitions in the bag, QoS per
topic, late topics found by discovery, durability on SIGKILL): ``isac_bringup.recorder_node``.

Where it differs from ros2bag: ``-a`` leaves out ``/rosout`` and ``/parameter_events``; a
run that recorded nothing removes its empty bag and exits 1; no services, compression,
splitting or ``--qos-profile-overrides-path``.
"""
from __future__ import annotations

import argparse
import re
import time
from pathlib import Path
from typing import Any

from isac_common.cliargs import USAGE_ERROR

from .common import CliError, add_namespace, normalize_name

NODE_NAME = 'rosbag2_recorder'


def add_parser(sub: Any) -> None:
    """Register ``record`` on the ``isac bag`` subparsers."""
    p = sub.add_parser('record', help='Record ROS data to a bag (Ctrl-C stops and closes it)')
    p.add_argument('topics', nargs='*', default=[], metavar='TOPIC', help='List of topics to record')
    p.add_argument('-a', '--all', action='store_true', help='Record all topics')
    p.add_argument('-e', '--regex', default=None, metavar='REGEX',
                   help='Record only topics matching the provided regular expression (default: no filter)')
    p.add_argument('-o', '--output', type=Path, default=None,
                   help='Destination of the bagfile to create (default: rosbag2_<date>-<time>)')
    p.add_argument('-s', '--storage', choices=('mcap', 'sqlite3'), default='mcap',
                   help='Storage identifier to be used (default: %(default)s)')
    p.add_argument('--use-sim-time', action='store_true',
                   help='Stamp messages with the ROS clock from /clock instead of the receive time')
    add_namespace(p)   # the recorder runs in NS: --regex matches there, the bag names NS


def _quoted(text: str) -> str:
    """A YAML single-quoted scalar (parameter values on the command line are YAML)."""
    return "'" + text.replace("'", "''") + "'"


def recorder_arguments(args: argparse.Namespace, ros_args: list[str]) -> tuple[Path, list[str]]:
    """The bag directory and the recorder's argv for ``args`` (raises CliError on bad input)."""
    topics = [normalize_name(t, args.namespace) for t in args.topics]
    if args.all and (topics or args.regex):
        raise CliError('give either topics, --all or --regex (with topics), not --all with others', USAGE_ERROR)
    if not (topics or args.all or args.regex):
        raise CliError('no topics to record: give TOPIC ..., -a/--all or -e/--regex REGEX', USAGE_ERROR)
    regex = '.*' if args.all else (args.regex or '')
    try:
        re.compile(regex)
    except re.error as exc:
        raise CliError(f'--regex {args.regex!r} is not a regular expression: {exc}', USAGE_ERROR) from None
    out = args.output or Path(time.strftime('rosbag2_%Y_%m_%d-%H_%M_%S'))
    if out.exists():
        raise CliError(f"Output folder '{out}' already exists.", USAGE_ERROR)
    if not out.resolve().parent.is_dir():
        raise CliError(f"the parent directory of '{out}' does not exist", USAGE_ERROR)
    # An empty list cannot be a parameter override: [''] names no topic.
    listed = '[' + ', '.join(_quoted(t) for t in (topics or [''])) + ']'
    argv = ['isac_bag_record', '--ros-args', '-r', f'__node:={NODE_NAME}',
            '-p', f'output:={_quoted(str(out.resolve()))}', '-p', f'storage:={args.storage}',
            '-p', f'topics:={listed}', '-p', f'include_regex:={_quoted(regex)}']
    if args.use_sim_time:
        argv += ['-p', 'use_sim_time:=true']
    if args.namespace != '/':
        argv += ['-r', f'__ns:={args.namespace}']
    extra = list(ros_args[1:]) if ros_args[:1] == ['--ros-args'] else list(ros_args)
    return out, argv + extra


def run(args: argparse.Namespace, ros_args: list[str]) -> int:
    """The ``record`` verb: the recorder node in this process until a signal stops it."""
    out, argv = recorder_arguments(args, ros_args)
    from isac_bringup.recorder_node import main as recorder_main
    print(f'[isac bag record] recording into {out} ({args.storage}); Ctrl-C stops and closes the bag',
          flush=True)
    return int(recorder_main(argv) or 0)
