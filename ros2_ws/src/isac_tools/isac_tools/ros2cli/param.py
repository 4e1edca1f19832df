"""``isac param list|get|set|dump``: ``ros2 param`` verbs over the standard parameter
services (``NODE/list_parameters``, ``get_parameters``, ``set_parameters``).

    isac param list NODE
    isac param get NODE NAME [--hide-type]
    isac param set NODE NAME VALUE        (VALUE is YAML: 3, 2.5, true, quick, "[1, 2]")
    isac param dump NODE                  (params-file YAML on stdout)
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import yaml

from isac_common.cliargs import ArgumentParser

from .common import CliError, add_spin_time, cli_node, run_verb, split_ros_args
from .node import find_node

PROG = 'isac param'
SERVICE_TIMEOUT = 5.0


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog=PROG, description='Various param related sub-commands (ros2 param)')
    sub = p.add_subparsers(dest='verb', metavar='VERB', required=True)
    ls = sub.add_parser('list', help='Output a list of available parameters')
    ls.add_argument('node_name')
    add_spin_time(ls, 5.0)
    get = sub.add_parser('get', help='Get parameter')
    get.add_argument('node_name')
    get.add_argument('parameter_name')
    get.add_argument('--hide-type', action='store_true', help='Hide the type information')
    add_spin_time(get, 5.0)
    st = sub.add_parser('set', help='Set parameter')
    st.add_argument('node_name')
    st.add_argument('parameter_name')
    st.add_argument('value', help='Value of the parameter (YAML)')
    add_spin_time(st, 5.0)
    dump = sub.add_parser('dump', help='Show all of the parameters of a node in a YAML file format')
    dump.add_argument('node_name')
    add_spin_time(dump, 5.0)
    return p


def main(argv: list[str] | None = None) -> int:
    own, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_args(own)
    verbs = {'list': _list, 'get': _get, 'set': _set, 'dump': _dump}
    return run_verb(f'{PROG} {args.verb}', lambda: verbs[args.verb](args, ros_args))


# --------------------------------------------------------------------------- values
def value_of(pv: Any) -> Any:
    """The Python value of an ``rcl_interfaces/ParameterValue`` (None if not set)."""
    from rcl_interfaces.msg import ParameterType as T
    return {
        T.PARAMETER_BOOL: lambda: pv.bool_value,
        T.PARAMETER_INTEGER: lambda: pv.integer_value,
        T.PARAMETER_DOUBLE: lambda: pv.double_value,
        T.PARAMETER_STRING: lambda: pv.string_value,
        T.PARAMETER_BYTE_ARRAY: lambda: [int.from_bytes(b, 'little') if isinstance(b, bytes) else int(b)
                                         for b in pv.byte_array_value],
        T.PARAMETER_BOOL_ARRAY: lambda: [bool(v) for v in pv.bool_array_value],
        T.PARAMETER_INTEGER_ARRAY: lambda: [int(v) for v in pv.integer_array_value],
        T.PARAMETER_DOUBLE_ARRAY: lambda: [float(v) for v in pv.double_array_value],
        T.PARAMETER_STRING_ARRAY: lambda: list(pv.string_array_value),
    }.get(pv.type, lambda: None)()


_LABELS = {1: 'Boolean value is:', 2: 'Integer value is:', 3: 'Double value is:', 4: 'String value is:',
           5: 'Byte values are:', 6: 'Boolean values are:', 7: 'Integer values are:',
           8: 'Double values are:', 9: 'String values are:'}


def parameter_value(text: str) -> Any:
    """A ParameterValue guessed from YAML text, as ``ros2 param set`` does."""
    from rcl_interfaces.msg import ParameterType as T, ParameterValue
    v = ParameterValue()
    try:
        y = yaml.safe_load(text)
    except yaml.YAMLError:
        y = text
    if isinstance(y, bool):
        v.type, v.bool_value = T.PARAMETER_BOOL, y
    elif isinstance(y, int):
        v.type, v.integer_value = T.PARAMETER_INTEGER, y
    elif isinstance(y, float):
        v.type, v.double_value = T.PARAMETER_DOUBLE, y
    elif isinstance(y, list) and y and all(isinstance(e, bool) for e in y):
        v.type, v.bool_array_value = T.PARAMETER_BOOL_ARRAY, y
    elif isinstance(y, list) and y and all(isinstance(e, int) and not isinstance(e, bool) for e in y):
        v.type, v.integer_array_value = T.PARAMETER_INTEGER_ARRAY, y
    elif isinstance(y, list) and y and all(isinstance(e, (int, float)) and not isinstance(e, bool) for e in y):
        v.type, v.double_array_value = T.PARAMETER_DOUBLE_ARRAY, [float(e) for e in y]
    elif isinstance(y, list) and y and all(isinstance(e, str) for e in y):
        v.type, v.string_array_value = T.PARAMETER_STRING_ARRAY, y
    else:
        v.type, v.string_value = T.PARAMETER_STRING, text
    return v


# --------------------------------------------------------------------------- service calls
def _call(node: Any, full_name: str, srv: Any, suffix: str, request: Any) -> Any:
    import rclpy
    client = node.create_client(srv, f'{full_name}/{suffix}')
    try:
        if not client.wait_for_service(timeout_sec=SERVICE_TIMEOUT):
            raise CliError(f'Wait for service timed out: {full_name}/{suffix} (does the node serve parameters?)')
        future = client.call_async(request)
        deadline = time.monotonic() + 30.0
        while not future.done():
            rclpy.spin_once(node, timeout_sec=0.1)
            if time.monotonic() > deadline:
                raise CliError(f'no response from {full_name}/{suffix} within 30 s')
        if future.exception() is not None:
            raise CliError(f"Exception while calling service of node '{full_name}': {future.exception()}")
        return future.result()
    finally:
        node.destroy_client(client)


def _resolve(node: Any, args: argparse.Namespace) -> str:
    base, ns = find_node(node, args.node_name, args.spin_time)
    return ns.rstrip('/') + '/' + base


def list_names(node: Any, full: str) -> list[str]:
    from rcl_interfaces.srv import ListParameters
    return sorted(_call(node, full, ListParameters, 'list_parameters', ListParameters.Request()).result.names)


def get_values(node: Any, full: str, names: list[str]) -> list[Any]:
    from rcl_interfaces.srv import GetParameters
    return list(_call(node, full, GetParameters, 'get_parameters', GetParameters.Request(names=names)).values)


def _list(args: argparse.Namespace, ros_args: list[str]) -> int:
    with cli_node('param', ros_args) as node:
        full = _resolve(node, args)
        for name in list_names(node, full):
            print(f'  {name}')
    return 0


def _get(args: argparse.Namespace, ros_args: list[str]) -> int:
    with cli_node('param', ros_args) as node:
        full = _resolve(node, args)
        values = get_values(node, full, [args.parameter_name])
    if not values or values[0].type == 0:
        raise CliError(f'Parameter not set: {args.parameter_name} (node {full})')
    value = value_of(values[0])
    print(value if args.hide_type else f'{_LABELS[values[0].type]} {value}')
    return 0


def _set(args: argparse.Namespace, ros_args: list[str]) -> int:
    from rcl_interfaces.msg import Parameter
    from rcl_interfaces.srv import SetParameters
    with cli_node('param', ros_args) as node:
        full = _resolve(node, args)
        req = SetParameters.Request(parameters=[Parameter(name=args.parameter_name,
                                                          value=parameter_value(args.value))])
        result = _call(node, full, SetParameters, 'set_parameters', req).results[0]
    if not result.successful:
        raise CliError('Setting parameter failed' + (f': {result.reason}' if result.reason else ''))
    print('Set parameter successful' + (f': {result.reason}' if result.reason else ''))
    return 0


def _dump(args: argparse.Namespace, ros_args: list[str]) -> int:
    with cli_node('param', ros_args) as node:
        full = _resolve(node, args)
        names = list_names(node, full)
        values = get_values(node, full, names) if names else []
    params: dict[str, Any] = {}
    for name, pv in zip(names, values):
        # dotted names nest, as in a params file
        where = params
        *parents, leaf = name.split('.')
        for part in parents:
            where = where.setdefault(part, {})
        where[leaf] = value_of(pv)
    print(yaml.safe_dump({full: {'ros__parameters': params}}, default_flow_style=False), end='')
    return 0


if __name__ == '__main__':
    sys.exit(main())
