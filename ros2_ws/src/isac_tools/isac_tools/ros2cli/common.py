"""Shared plumbing of the ros2cli-like verbs: a hidden CLI node, graph discovery with a
settle time, QoS options and adaptation, and the one-line error convention.

Every verb module has ``main(argv) -> int``. Errors are raised as :class:`CliError` and
printed by :func:`run_verb` as one line on stderr (``isac topic echo: error: ...``) with
a non-zero exit code; Ctrl-C (SIGINT) of a streaming verb exits 0, like ros2cli.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Sequence

DEFAULT_SPIN_TIME = 2.0


class CliError(Exception):
    """A user-facing failure: the message is one line, the verb exits with ``code``."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code
        self.reported = False


# The verb being run (set by run_verb), so that cli_node can say an error before teardown.
_current_prog: str | None = None


def _report(exc: CliError) -> None:
    if not exc.reported:
        print(f'{_current_prog or "isac"}: error: {exc}', file=sys.stderr, flush=True)
        exc.reported = True


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into the verb's own arguments and ``--ros-args ...`` for rclpy."""
    argv = list(argv)
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        return argv[:i], argv[i:]
    return argv, []


def add_spin_time(parser: argparse.ArgumentParser, default: float = DEFAULT_SPIN_TIME) -> None:
    parser.add_argument('--spin-time', type=float, default=default, metavar='S',
                        help='seconds to wait for discovery of the graph (default: %(default)s); '
                             'the wait ends early once what was asked for is seen')


def run_verb(prog: str, fn: Callable[[], int | None]) -> int:
    """Run one verb: CliError -> one line on stderr and its code; Ctrl-C -> 0."""
    global _current_prog
    _current_prog = prog
    try:
        return int(fn() or 0)
    except CliError as exc:
        _report(exc)
        return exc.code
    except KeyboardInterrupt:
        return 0
    except BrokenPipeError:  # `| head` closed our stdout
        try:
            sys.stdout = open(os.devnull, 'w')
        except OSError:
            pass
        return 0


@contextmanager
def cli_node(verb: str, ros_args: Sequence[str] = ()) -> Iterator[Any]:
    """An rclpy node named ``_isac_cli_<verb>_<pid>`` (hidden, like ros2cli's
    ``_ros2cli_*`` nodes) in the default context, torn down in order on exit: the node, the
    context's shutdown (which also ends rclpy's global executor), then the context itself
    (the DDS participant goes here, while the interpreter is whole, not whenever its
    finalization collects the handle).  A CliError is said *before* the teardown: the
    message is what the user asked for, and a crash in the middleware while the participant
    is destroyed must not swallow it (a fresh-clone CI saw exit -11 with an empty stderr)."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    rclpy.init(args=['isac', *ros_args])
    context = rclpy.get_default_context()
    node = rclpy.create_node(f'_isac_cli_{verb}_{os.getpid()}', start_parameter_services=False)
    try:
        yield node
    except ExternalShutdownException:
        pass
    except CliError as exc:
        _report(exc)
        raise
    finally:
        try:
            node.destroy_node()
        finally:
            rclpy.try_shutdown()
            context.destroy()


def spin_for(node: Any, seconds: float) -> None:
    """Spin ``node`` (its own context) for ``seconds``."""
    import rclpy
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and node.context.ok():
        rclpy.spin_once(node, timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))


def graph_snapshot(node: Any) -> tuple:
    """Everything the graph API shows, hashable (to notice when discovery has settled)."""
    topics = tuple(sorted((n, tuple(t)) for n, t in node.get_topic_names_and_types()))
    services = tuple(sorted((n, tuple(t)) for n, t in node.get_service_names_and_types()))
    nodes = tuple(sorted(node.get_node_names_and_namespaces()))
    return topics, services, nodes


def wait_for_graph(node: Any, spin_time: float, until: Callable[[], bool] | None = None,
                   settle: float = 0.5) -> bool:
    """Wait for discovery.

    With ``until``: return True as soon as it holds, False after ``spin_time``.
    Without: spin at least ``spin_time``, then until the graph has not changed for
    ``settle`` seconds (at most ``3 * spin_time`` in all); returns True.
    """
    start = time.monotonic()
    if until is not None:
        while True:
            if until():
                return True
            if time.monotonic() - start >= spin_time:
                return False
            spin_for(node, 0.05)
    last, changed = graph_snapshot(node), time.monotonic()
    while True:
        spin_for(node, 0.05)
        now = time.monotonic()
        snap = graph_snapshot(node)
        if snap != last:
            last, changed = snap, now
        if now - start >= spin_time and (now - changed >= settle or now - start >= 3 * spin_time):
            return True


def is_hidden_name(name: str) -> bool:
    """ROS hidden names: any path component starting with an underscore."""
    return any(part.startswith('_') for part in name.split('/') if part)


def full_node_names(node: Any) -> list[str]:
    """Fully qualified names of the nodes in the graph, sorted."""
    out = []
    for name, ns in node.get_node_names_and_namespaces():
        out.append(ns.rstrip('/') + '/' + name)
    return sorted(set(out))


def namespace_arg(text: str) -> str:
    """argparse type of ``--namespace``: a ROS namespace, made absolute (bad: exit 2, one line)."""
    from isac_common.topics import namespace_error, normalize_namespace
    if namespace_error(text):
        raise argparse.ArgumentTypeError(f'{text!r} is not a ROS namespace: {namespace_error(text)}')
    return normalize_namespace(text)


def add_namespace(parser: argparse.ArgumentParser) -> None:
    """``--namespace NS``: relative names (``uav/odometry``, the table's) resolve in NS, as a
    node of that graph resolves them (``isac mission --namespace``)."""
    parser.add_argument('--namespace', type=namespace_arg, default='/', metavar='NS',
                        help="(isac extension) namespace in which a relative name resolves, e.g. uav1: "
                             "uav/odometry is /uav1/uav/odometry (default: '/', as ros2cli)")


def normalize_name(name: str, namespace: str = '/') -> str:
    """A relative topic/service/node name is taken relative to ``namespace`` (default ``/``, our
    CLI node's namespace), as ros2cli's expansion does; an absolute one stays."""
    from isac_common.topics import qualified
    return qualified(name, namespace)


# --------------------------------------------------------------------------- QoS
_RELIABILITY = ('system_default', 'reliable', 'best_effort')
_DURABILITY = ('system_default', 'transient_local', 'volatile')
_HISTORY = ('system_default', 'keep_last', 'keep_all')


def add_qos_arguments(parser: argparse.ArgumentParser, what: str) -> None:
    """ros2cli's ``--qos-*`` options (unset ones adapt to the publishers)."""
    parser.add_argument('--qos-reliability', choices=_RELIABILITY, default=None,
                        help=f'reliability of the {what} (default: adapt to the publishers)')
    parser.add_argument('--qos-durability', choices=_DURABILITY, default=None,
                        help=f'durability of the {what} (default: adapt to the publishers)')
    parser.add_argument('--qos-history', choices=_HISTORY, default=None,
                        help=f'history of the {what} (default: keep_last)')
    parser.add_argument('--qos-depth', type=int, default=None, metavar='N',
                        help=f'queue depth of the {what} (default: 10)')


def choose_qos(node: Any, topic: str, args: argparse.Namespace, default_depth: int = 10) -> Any:
    """The subscription QoS: explicit ``--qos-*`` options win; otherwise reliable only if
    every publisher is reliable and transient_local only if every publisher is (so a
    latched topic is received late, and a best-effort one is matched at all)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    infos = node.get_publishers_info_by_topic(topic)
    rel = ReliabilityPolicy.RELIABLE
    dur = DurabilityPolicy.VOLATILE
    if infos:
        if any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
            rel = ReliabilityPolicy.BEST_EFFORT
        if all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos):
            dur = DurabilityPolicy.TRANSIENT_LOCAL
    if args.qos_reliability:
        rel = ReliabilityPolicy[args.qos_reliability.upper()]
    if args.qos_durability:
        dur = DurabilityPolicy[args.qos_durability.upper()]
    hist = HistoryPolicy[(args.qos_history or 'keep_last').upper()]
    depth = args.qos_depth if args.qos_depth is not None else default_depth
    if depth < 1 and hist == HistoryPolicy.KEEP_LAST:
        raise CliError(f'--qos-depth must be at least 1, not {depth}')
    return QoSProfile(history=hist, depth=max(depth, 1), reliability=rel, durability=dur)


def type_of_topic(node: Any, topic: str) -> list[str]:
    """The types the graph reports for ``topic`` (empty if unknown)."""
    for name, types in node.get_topic_names_and_types():
        if name == topic:
            return list(types)
    return []


def wait_for_topic_type(node: Any, topic: str, spin_time: float) -> str:
    """The single type of ``topic``, waiting up to ``spin_time`` for discovery."""
    wait_for_graph(node, spin_time, until=lambda: bool(type_of_topic(node, topic)))
    types = type_of_topic(node, topic)
    if not types:
        raise CliError(f'Could not determine the type for the passed topic {topic!r} '
                       f'(not in the graph after {spin_time:g} s; is ROS_DOMAIN_ID the same?)')
    if len(types) > 1:
        raise CliError(f'topic {topic!r} has more than one type: [{", ".join(types)}]; pass one')
    return types[0]


def print_names_and_types(entries: list, count_only: bool, show_types: bool) -> int:
    """The output of ``topic list`` / ``service list``: a count, or one name per line
    (``name [type, ...]`` with ``-t``), as ros2cli prints them."""
    if count_only:
        print(len(entries))
        return 0
    for name, types in entries:
        print(f'{name} [{", ".join(types)}]' if show_types else name)
    return 0
