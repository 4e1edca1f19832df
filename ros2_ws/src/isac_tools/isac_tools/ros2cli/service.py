"""``isac service list|type|call``: ``ros2 service`` verbs.

    isac service list [-t] [-c] [--include-hidden-services]
    isac service type SERVICE
    isac service call SERVICE TYPE ['YAML'] [--timeout S]

``call`` prints ``requester: making request: <repr>`` like ros2cli, then ``response:``
followed by the response **as YAML** in ``topic echo``'s layout (ros2cli prints the
Python repr there), so scripts can ``yaml.safe_load`` everything after ``response:``.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from isac_common.cliargs import ArgumentParser

from .common import (CliError, add_namespace, add_spin_time, cli_node, is_hidden_name, normalize_name,
                     run_verb, split_ros_args, wait_for_graph, print_names_and_types)
from .msgyaml import TypeNotFound, YamlMismatch, get_interface, message_from_yaml, message_to_yaml

PROG = 'isac service'


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog=PROG, description='Various service related sub-commands (ros2 service)')
    sub = p.add_subparsers(dest='verb', metavar='VERB', required=True)
    ls = sub.add_parser('list', help='Output a list of available services')
    ls.add_argument('-t', '--show-types', action='store_true', help='Additionally show the service type')
    ls.add_argument('-c', '--count-services', action='store_true', help='Only display the number of services')
    ls.add_argument('--include-hidden-services', action='store_true', help='Consider hidden services as well')
    add_spin_time(ls)
    typ = sub.add_parser('type', help="Output a service's type")
    typ.add_argument('service_name')
    add_namespace(typ)
    add_spin_time(typ, 5.0)
    call = sub.add_parser('call', help='Call a service')
    call.add_argument('service_name', help="Name of the ROS service to call (e.g. '/isac_beamformer/solve')")
    call.add_argument('service_type', help="Type of the ROS service (e.g. 'isac_msgs/srv/SolveBeamforming')")
    call.add_argument('values', nargs='?', default='{}',
                      help="Values to fill the service request with in YAML format (e.g. '{a: 1, b: 2}'), "
                           'otherwise the service request is sent with default values')
    call.add_argument('--stdin', action='store_true', help='Read the request values from standard input')
    call.add_argument('--timeout', type=float, default=10.0, metavar='S',
                      help='(isac extension) seconds to wait for the service to become available '
                           '(default: %(default)s); ros2cli waits forever')
    call.add_argument('--response-timeout', type=float, default=None, metavar='S',
                      help='(isac extension) seconds to wait for the response (default: forever)')
    add_namespace(call)
    return p


def main(argv: list[str] | None = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(own)
    verbs = {'list': _list, 'type': _type, 'call': _call}
    return run_verb(f'{PROG} {args.verb}', lambda: verbs[args.verb](args, ros_args))


def _types_of(node: Any, service: str) -> list[str]:
    for name, types in node.get_service_names_and_types():
        if name == service:
            return list(types)
    return []


def _list(args: argparse.Namespace, ros_args: list[str]) -> int:
    with cli_node('service', ros_args) as node:
        wait_for_graph(node, args.spin_time)
        services = sorted((n, t) for n, t in node.get_service_names_and_types()
                          if (args.include_hidden_services or not is_hidden_name(n))
                          and not n.startswith(f'/{node.get_name()}/'))
    return print_names_and_types(services, args.count_services, args.show_types)


def _type(args: argparse.Namespace, ros_args: list[str]) -> int:
    service = normalize_name(args.service_name, args.namespace)
    with cli_node('service', ros_args) as node:
        wait_for_graph(node, args.spin_time, until=lambda: bool(_types_of(node, service)))
        types = _types_of(node, service)
    if not types:
        raise CliError(f'Unknown service {service!r}')
    for t in types:
        print(t)
    return 0


def _call(args: argparse.Namespace, ros_args: list[str]) -> int:
    import rclpy
    service = normalize_name(args.service_name, args.namespace)
    try:
        srv = get_interface(args.service_type, 'srv')
    except TypeNotFound as exc:
        raise CliError(str(exc)) from None
    text = sys.stdin.read() if args.stdin else args.values
    try:
        request = message_from_yaml(srv.Request, text)
    except YamlMismatch as exc:
        raise CliError(f'Failed to populate field: {exc}') from None
    with cli_node('requester', ros_args) as node:
        client = node.create_client(srv, service)
        if not client.service_is_ready():
            print('waiting for service to become available...', flush=True)
            deadline = time.monotonic() + args.timeout
            while not client.wait_for_service(timeout_sec=0.2):
                if time.monotonic() > deadline:
                    known = _types_of(node, service)
                    if known and args.service_type not in known and _norm_type(args.service_type) not in known:
                        raise CliError(f'service {service!r} has type {", ".join(known)}, not '
                                       f'{args.service_type}')
                    raise CliError(f'service {service!r} not available within {args.timeout:g} s '
                                   f'(unknown service, or no server of type {args.service_type})')
        known = _types_of(node, service)
        if known and _norm_type(args.service_type) not in known:
            raise CliError(f'service {service!r} has type {", ".join(known)}, not {args.service_type}')
        print(f'requester: making request: {request!r}\n', flush=True)
        future = client.call_async(request)
        deadline = None if args.response_timeout is None else time.monotonic() + args.response_timeout
        while not future.done() and node.context.ok():
            rclpy.spin_once(node, timeout_sec=0.1)
            if deadline is not None and time.monotonic() > deadline:
                raise CliError(f'no response from {service!r} within {args.response_timeout:g} s')
        if not future.done():
            return 0  # interrupted
        if future.exception() is not None:
            raise CliError(f'Exception while calling service: {future.exception()!r}')
        print('response:')
        print(message_to_yaml(future.result()), flush=True)
    return 0


def _norm_type(name: str) -> str:
    parts = name.split('/')
    return f'{parts[0]}/srv/{parts[1]}' if len(parts) == 2 else name


if __name__ == '__main__':
    sys.exit(main())
