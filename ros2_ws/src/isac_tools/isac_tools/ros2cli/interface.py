"""``isac interface list|show|packages|package``: ``ros2 interface`` verbs from the ament index.

    isac interface list [-m] [-s] [-a]
    isac interface show TYPE [--all-comments | --no-comments]      (TYPE '-' reads stdin)
    isac interface packages [-m] [-s] [-a]
    isac interface package PKG

Output as ros2cli prints it: ``list`` prints ``Messages:`` / ``Services:`` / ``Actions:``
with one ``pkg/msg/Type`` per line indented by four spaces; ``show`` prints the installed
definition file line by line and, under each field of a nested type, that type's definition
indented by one tab per level (nested comments and blank lines only with ``--all-comments``;
``--no-comments`` drops comments and blank lines everywhere). Lines are classified with
rosidl_adapter's parser, as ros2cli does. No graph, no rclpy: nothing to discover.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Iterator

from isac_common.cliargs import ArgumentParser

from isac_common.cliargs import USAGE_ERROR

from .common import CliError, run_verb
from .msgyaml import interface_packages

PROG = 'isac interface'
KINDS = (('msg', 'Messages'), ('srv', 'Services'), ('action', 'Actions'))


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(prog=PROG, description='Show information about ROS interfaces (ros2 interface)')
    sub = p.add_subparsers(dest='verb', metavar='VERB', required=True)
    for name, text in (('list', 'List all interface types available'),
                       ('packages', 'Output a list of packages that provide interfaces')):
        ls = sub.add_parser(name, help=text)
        ls.add_argument('-m', '--only-msgs', action='store_true', help='Print out only the message types')
        ls.add_argument('-s', '--only-srvs', action='store_true', help='Print out only the service types')
        ls.add_argument('-a', '--only-actions', action='store_true', help='Print out only the action types')
    pkg = sub.add_parser('package', help='Output a list of available interface types within one package')
    pkg.add_argument('package_name', help="Name of the ROS package (e.g. 'isac_msgs')")
    show = sub.add_parser('show', help='Output the interface definition')
    group = show.add_mutually_exclusive_group()
    group.add_argument('--all-comments', action='store_true',
                       help='Show all comments, including for nested interface definitions')
    group.add_argument('--no-comments', action='store_true', help='Show no comments or whitespace')
    show.add_argument('type', help="Interface type (e.g. 'isac_msgs/msg/SlotBeamforming'); "
                                   "'-' reads it from stdin (e.g. isac topic type /x | isac interface show -)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(sys.argv[1:] if argv is None else argv)
    verbs = {'list': _list, 'packages': _packages, 'package': _package, 'show': _show}
    return run_verb(f'{PROG} {args.verb}', lambda: verbs[args.verb](args))


# --------------------------------------------------------------------------- index
def interfaces(kind: str) -> dict[str, list[str]]:
    """Package -> sorted type names of ``kind`` ('msg', 'srv', 'action') in the ament index."""
    out: dict[str, list[str]] = {}
    for pkg, files in interface_packages().items():
        names = sorted({f.split('/', 1)[1].rsplit('.', 1)[0] for f in files if f.startswith(kind + '/')})
        if names:
            out[pkg] = names
    return out


def _kinds(args: argparse.Namespace) -> list[tuple[str, str]]:
    chosen = [k for k, flag in zip(KINDS, (args.only_msgs, args.only_srvs, args.only_actions)) if flag]
    return chosen or list(KINDS)


def _list(args: argparse.Namespace) -> int:
    for kind, title in _kinds(args):
        print(f'{title}:')
        table = interfaces(kind)
        for pkg in sorted(table):
            for name in table[pkg]:
                print(f'    {pkg}/{kind}/{name}')
    return 0


def _packages(args: argparse.Namespace) -> int:
    pkgs = set()
    for kind, _ in _kinds(args):
        pkgs |= set(interfaces(kind))
    for pkg in sorted(pkgs):
        print(pkg)
    return 0


def _package(args: argparse.Namespace) -> int:
    files = interface_packages().get(args.package_name)
    if files is None:
        raise CliError(f"Unknown package '{args.package_name}'", USAGE_ERROR)
    names = sorted({f'{args.package_name}/{f.rsplit(".", 1)[0]}' for f in files
                    if f.split('/', 1)[0] in ('msg', 'srv', 'action')})
    for name in names:
        print(name)
    return 0


# --------------------------------------------------------------------------- show
def interface_path(identifier: str) -> Path:
    """The installed definition file of ``pkg/kind/Name`` (``share/pkg/kind/Name.kind``)."""
    parts = identifier.split('/')
    if len(parts) != 3 or not all(parts):
        raise CliError(f"Invalid name '{identifier}'. Expected three parts separated by '/'", USAGE_ERROR)
    pkg, kind, name = parts
    if kind not in ('msg', 'srv', 'action'):
        raise CliError(f"Invalid name '{identifier}': the middle part must be msg, srv or action", USAGE_ERROR)
    files = interface_packages().get(pkg)
    if files is None:
        raise CliError(f"Unknown package '{pkg}' (no interface package of that name in the ament index)", USAGE_ERROR)
    if f'{kind}/{name}.{kind}' not in files:
        have = sorted({f.split('/', 1)[1].rsplit('.', 1)[0] for f in files if f.startswith(kind + '/')})
        raise CliError(f"Could not find the interface '{identifier}' (package {pkg} has {kind}: "
                       f"{', '.join(have) or 'none'})", USAGE_ERROR)
    from ament_index_python.packages import get_package_share_directory
    path = Path(get_package_share_directory(pkg)) / kind / f'{name}.{kind}'
    if not path.is_file():
        raise CliError(f'the definition file {path} of {identifier} is missing')
    return path


class _Line:
    """One line of a definition file, classified by rosidl_adapter's parser."""

    def __init__(self, pkg: str, name: str, text: str) -> None:
        from rosidl_adapter.parser import (ACTION_REQUEST_RESPONSE_SEPARATOR, SERVICE_REQUEST_RESPONSE_SEPARATOR,
                                           parse_message_string)
        self.text = text
        self.spec = None
        if text not in (SERVICE_REQUEST_RESPONSE_SEPARATOR, ACTION_REQUEST_RESPONSE_SEPARATOR):
            try:
                self.spec = parse_message_string(pkg_name=pkg, msg_name=name, message_string=text)
            except Exception as exc:  # noqa: BLE001 - the parser raises several kinds
                raise CliError(f'cannot parse the line {text!r} of {pkg}/{name}: {exc}') from None
        self.field = self.spec.fields[0] if self.spec is not None and self.spec.fields else None

    @property
    def is_comment(self) -> bool:
        return bool(self.spec is not None and not self.spec.fields and self.spec.annotations.get('comment'))

    @property
    def trailing_comment(self) -> str | None:
        if self.field is not None and self.field.annotations.get('comment'):
            return self.field.annotations['comment'][0]
        return None

    def without_comment(self) -> str:
        """The field declaration without its trailing ``# ...`` (a '#' inside a string
        default value is not a comment)."""
        start = 0
        default = getattr(self.field, 'default_value', None)
        if isinstance(default, str) and '#' in default:
            start = self.text.find(default) + len(default)
        cut = self.text.find('#', max(start, 0))
        return (self.text[:cut] if cut >= 0 else self.text).rstrip()

    @property
    def nested_type(self) -> str | None:
        """``pkg/msg/Type`` of a field of a message type (arrays stripped)."""
        if self.field is None or '/' not in str(self.field.type):
            return None
        text = str(self.field.type)
        if self.field.type.is_array:
            text = text[:text.find('[')]
        return text.replace('/', '/msg/')


def definition_lines(identifier: str, show_comments: bool = True, show_nested_comments: bool = False,
                     level: int = 0) -> Iterator[str]:
    """The lines ``interface show`` prints for ``identifier`` (see the module docstring)."""
    path = interface_path(identifier)   # validates the name first
    pkg, _kind, name = identifier.split('/')
    for raw in path.read_text().splitlines():
        line = _Line(pkg, name, raw.rstrip())
        text = line.text
        keep = True
        if not show_comments:
            if not text or line.is_comment:
                keep = False
            elif line.trailing_comment is not None:
                text = line.without_comment()
        if keep:
            yield '\t' * level + text if text else ''
        if line.nested_type:
            yield from definition_lines(line.nested_type, show_nested_comments, show_nested_comments, level + 1)


def _show(args: argparse.Namespace) -> int:
    ident = args.type
    if ident == '-':
        ident = sys.stdin.readline().strip()
        if not ident:
            raise CliError('expected an interface type on stdin', USAGE_ERROR)
    show_top = args.all_comments or not args.no_comments
    for text in definition_lines(ident, show_top, args.all_comments):
        print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
