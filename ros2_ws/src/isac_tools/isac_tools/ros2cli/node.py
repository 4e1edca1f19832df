"""``isac node list|info``: ``ros2 node`` verbs.

    isac node list [-a] [-c]
    isac node info NODE [--include-hidden]
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from isac_common.cliargs import ArgumentParser

from .common import (CliError, add_spin_time, cli_node, full_node_names, is_hidden_name, run_verb,
                     split_ros_args, wait_for_graph)

PROG = 'isac node'


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog=PROG, description='Various node related sub-commands (ros2 node)')
    sub = p.add_subparsers(dest='verb', metavar='VERB', required=True)
    ls = sub.add_parser('list', help='Output a list of available nodes')
    ls.add_argument('-a', '--all', action='store_true', help='Display all nodes even hidden ones')
    ls.add_argument('-c', '--count-nodes', action='store_true', help='Only display the number of nodes discovered')
    add_spin_time(ls)
    info = sub.add_parser('info', help='Output information about a node')
    info.add_argument('node_name', help='Node name to request information')
    info.add_argument('--include-hidden', action='store_true', help='Display hidden topics, services, and actions')
    add_spin_time(info, 5.0)
    return p


def main(argv: list[str] | None = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(own)
    verbs = {'list': _list, 'info': _info}
    return run_verb(f'{PROG} {args.verb}', lambda: verbs[args.verb](args, ros_args))


def _list(args: argparse.Namespace, ros_args: list[str]) -> int:
    with cli_node('node', ros_args) as node:
        wait_for_graph(node, args.spin_time)
        names = [n for n in full_node_names(node) if args.all or not is_hidden_name(n)]
    if args.count_nodes:
        print(len(names))
    else:
        for n in names:
            print(n)
    return 0


def find_node(node: Any, name: str, spin_time: float) -> tuple[str, str]:
    """(name, namespace) of the node ``name`` (``/ns/name`` or ``name``); CliError if absent."""
    full = name if name.startswith('/') else '/' + name
    wait_for_graph(node, spin_time, until=lambda: full in full_node_names(node))
    if full not in full_node_names(node):
        raise CliError(f'Node not found: {full}')
    ns, _, base = full.rpartition('/')
    return base, ns or '/'


def _info(args: argparse.Namespace, ros_args: list[str]) -> int:
    with cli_node('node', ros_args) as node:
        base, ns = find_node(node, args.node_name, args.spin_time)
        wait_for_graph(node, 0.5)

        def keep(items: list[tuple[str, list[str]]]) -> list[tuple[str, list[str]]]:
            return sorted((n, t) for n, t in items if args.include_hidden or not is_hidden_name(n))
        sections = [
            ('Subscribers', keep(node.get_subscriber_names_and_types_by_node(base, ns))),
            ('Publishers', keep(node.get_publisher_names_and_types_by_node(base, ns))),
            ('Service Servers', keep(node.get_service_names_and_types_by_node(base, ns))),
            ('Service Clients', keep(node.get_client_names_and_types_by_node(base, ns))),
        ]
        print(ns.rstrip('/') + '/' + base)
        for title, items in sections:
            print(f'  {title}:')
            for name, types in items:
                print(f'    {name}: {", ".join(types)}')
        # rclpy has no action graph API; actions are listed by ros2cli but none exist here.
        print('  Action Servers:')
        print('  Action Clients:')
    return 0


if __name__ == '__main__':
    sys.exit(main())
