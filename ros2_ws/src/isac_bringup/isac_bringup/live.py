"""`isac live`: serve a running graph to Foxglove over WebSocket (the ``isac_live live`` node,
attached by ROS domain and namespace). Open ``ws://HOST:PORT`` in Foxglove (Open connection ->
Foxglove WebSocket). `isac mission --live` starts the same node as one process of the mission."""
from __future__ import annotations

import argparse
import os
import socket
import sys
from typing import Optional

from isac_common.cliargs import USAGE_ERROR, ArgumentParser, fail
from isac_common.topics import namespace_error

from .domains import MAX_DOMAIN_ID

DEFAULT_PORT = 8765       # Foxglove's usual WebSocket port
DEFAULT_HOST = '127.0.0.1'


def port_problem(port: int, host: str = DEFAULT_HOST) -> Optional[str]:
    """Why ``port`` cannot be served on ``host`` (out of range, taken), or None. Port 0 = any free one."""
    if not 0 <= port <= 65535:
        return f'--port must be in 0..65535 (0: a free port), not {port}'
    if port == 0:
        return None
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError as exc:
            return f'--port {port}: cannot listen on {host}:{port} ({exc.strerror})'
    return None


def node_arguments(port: int, host: str = DEFAULT_HOST, namespace: str = '') -> list[str]:
    """``--ros-args`` of the live node (its parameters; the node is named ``live``)."""
    args = ['--ros-args', '-r', '__node:=live', '-p', f'port:={port}', '-p', f'host:={host}']
    if namespace:
        args += ['-p', f'namespace:={namespace}']
    return args


def executable() -> str:
    from ament_index_python.packages import get_package_prefix
    return os.path.join(get_package_prefix('isac_live'), 'lib', 'isac_live', 'live')


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = ArgumentParser(prog='isac live', description=__doc__)
    ap.add_argument('--domain', type=int, default=None,
                    help="ROS domain of the graph (default: ROS_DOMAIN_ID; a mission prints its domain)")
    ap.add_argument('--namespace', default='', help="the graph's namespace (default: none, topics at /)")
    ap.add_argument('--port', type=int, default=DEFAULT_PORT, help='WebSocket port; 0: a free one, printed')
    ap.add_argument('--host', default=DEFAULT_HOST, help='address to listen on (0.0.0.0: every interface)')
    return ap.parse_args(argv)


def main(argv: Optional[list[str]] = None) -> int:
    args = parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.domain is not None and not 0 <= args.domain <= MAX_DOMAIN_ID:
        return fail('isac live', f'--domain must be in 0..{MAX_DOMAIN_ID}, not {args.domain}', USAGE_ERROR)
    if args.namespace and namespace_error(args.namespace):
        return fail('isac live', f'--namespace {args.namespace!r} is not a ROS namespace (e.g. /uav1): '
                    f'{namespace_error(args.namespace)}', USAGE_ERROR)
    problem = port_problem(args.port, args.host)
    if problem:
        return fail('isac live', problem, USAGE_ERROR)
    if args.domain is not None:
        os.environ['ROS_DOMAIN_ID'] = str(args.domain)
    exe = executable()
    # the node replaces this process: Ctrl-C reaches it directly and it exits cleanly
    os.execv(exe, [exe, *node_arguments(args.port, args.host, args.namespace)])
    return 0  # not reached


if __name__ == '__main__':
    sys.exit(main())
