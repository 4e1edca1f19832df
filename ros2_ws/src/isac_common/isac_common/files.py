"""The one defensive reader of the project's input files (scenarios, ROS params YAML,
disturbance profiles, analysis inputs): :func:`read_mapping`.

A file is refused with one :class:`~isac_common.errors.InputError` line naming the file
(and the field where there is one) when it is

- not a regular file, or larger than ``max_bytes`` (checked with ``stat`` before reading);
- not UTF-8 text (the byte offset is named);
- not YAML/JSON, nested deeper than ``max_depth``, or uses YAML aliases (``*name``: an
  alias bomb expands a few hundred bytes into gigabytes in whoever walks the result);
- holding a duplicate key in any mapping (PyYAML and ``json`` silently keep the last one);
- holding a non-string key, or NaN/inf anywhere (unless ``allow_nonfinite``);
- empty, or not a mapping at the top level.

YAML is read with the safe loader plus the YAML 1.2 float syntax (``1e5``, which
PyYAML's YAML 1.1 resolver reads as a string). Nothing here allocates more than the
file's own size times a small factor.
"""
from __future__ import annotations

import json
import math
import os
import re
import stat
from pathlib import Path
from typing import Any, Mapping

import yaml

from .errors import InputError

__all__ = ['InputError', 'read_mapping', 'parse_mapping', 'check_tree',
           'DEFAULT_MAX_BYTES', 'DEFAULT_MAX_DEPTH']

DEFAULT_MAX_BYTES = 16 * 1024 * 1024   # the largest input file: far above any scenario or params file
DEFAULT_MAX_DEPTH = 32                 # nesting of mappings/lists (a scenario needs 3)
_MAX_DUP_KEY_REPR = 60


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader that refuses duplicate keys, aliases and deep nesting."""

    max_depth = DEFAULT_MAX_DEPTH

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.events.AliasEvent):
            ev = self.peek_event()
            raise _Refused(f'YAML alias *{ev.anchor} at line {ev.start_mark.line + 1}: aliases are not accepted')
        self._depth += 1
        try:
            if self._depth > self.max_depth:
                mark = self.peek_event().start_mark
                raise _Refused(f'nested deeper than {self.max_depth} levels at line {mark.line + 1}')
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        if isinstance(node, yaml.MappingNode):
            seen: dict[Any, int] = {}
            for key_node, _ in node.value:
                if key_node.tag == 'tag:yaml.org,2002:merge':
                    raise _Refused(f'YAML merge key << at line {key_node.start_mark.line + 1}: not accepted')
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:
                    raise _Refused(f'unhashable mapping key at line {key_node.start_mark.line + 1}') from None
                line = key_node.start_mark.line + 1
                if key in seen:
                    raise _Refused(f'duplicate key {_short(key)} at line {line} (first at line {seen[key]})',
                                   field=str(key))
                seen[key] = line
        return super().construct_mapping(node, deep=deep)


# YAML 1.2 floats without a dot or exponent sign (1e5, 2E-3 is already 1.1): PyYAML 1.1 reads them as str.
_StrictLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float', re.compile(r'^[-+]?[0-9]+[eE][-+]?[0-9]+$'), list('-+0123456789'))


class _Refused(Exception):
    def __init__(self, detail: str, field: str = '') -> None:
        super().__init__(detail)
        self.detail = detail
        self.field = field


def _short(key: Any) -> str:
    r = repr(key)
    return r if len(r) <= _MAX_DUP_KEY_REPR else r[:_MAX_DUP_KEY_REPR] + '...'


def _json_pairs(pairs: list) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise _Refused(f'duplicate key {_short(k)}', field=str(k))
        out[k] = v
    return out


def _json_constant(name: str) -> float:
    raise _Refused(f'{name} is not accepted')


def _fmt_path(path: tuple) -> str:
    out = ''
    for p in path:
        out += f'[{p}]' if isinstance(p, int) else (f'.{p}' if out else str(p))
    return out or '<root>'


def check_tree(value: Any, *, allow_nonfinite: bool = False, max_depth: int = DEFAULT_MAX_DEPTH,
               source: str = '') -> None:
    """Walk a parsed document (iteratively: no recursion limit): mapping keys are strings,
    floats are finite (unless ``allow_nonfinite``), nesting is at most ``max_depth``."""
    stack: list[tuple[Any, tuple]] = [(value, ())]
    while stack:
        v, path = stack.pop()
        if len(path) > max_depth:
            raise InputError(f'nested deeper than {max_depth} levels', source=source, field=_fmt_path(path))
        if isinstance(v, Mapping):
            for k, item in v.items():
                if not isinstance(k, str):
                    raise InputError(f'key {_short(k)} is not a string', source=source,
                                     field=_fmt_path(path) if path else '<root>')
                stack.append((item, path + (k,)))
        elif isinstance(v, (list, tuple)):
            stack.extend((item, path + (i,)) for i, item in enumerate(v))
        elif isinstance(v, float) and not allow_nonfinite and not math.isfinite(v):
            raise InputError(f'{v} is not accepted (values must be finite)', source=source,
                             field=_fmt_path(path))


def parse_mapping(text: str, *, fmt: str = 'yaml', source: str = '', allow_nonfinite: bool = False,
                  max_depth: int = DEFAULT_MAX_DEPTH, allow_empty: bool = False) -> dict:
    """Parse YAML or JSON text into a mapping with the checks of :func:`read_mapping`."""
    if fmt not in ('yaml', 'json'):
        raise ValueError(f'fmt must be yaml or json, not {fmt!r}')
    try:
        if fmt == 'json':
            data = json.loads(text, object_pairs_hook=_json_pairs,
                              parse_constant=_json_constant if not allow_nonfinite else None)
        else:
            loader = _StrictLoader(text)
            loader.max_depth = max_depth
            try:
                data = loader.get_single_data()
            finally:
                loader.dispose()
    except _Refused as exc:
        raise InputError(exc.detail, source=source, field=exc.field) from None
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        raise InputError(f'invalid YAML{where}: {exc.problem or exc.context}', source=source) from None
    except yaml.YAMLError as exc:
        raise InputError(f'invalid YAML: {exc}', source=source) from None
    except json.JSONDecodeError as exc:
        raise InputError(f'invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}', source=source) from None
    except RecursionError:
        raise InputError('nested too deeply', source=source) from None
    except (ValueError, TypeError, OverflowError) as exc:   # e.g. json's int digit limit
        raise InputError(f'invalid {fmt.upper()}: {exc}', source=source) from None
    if data is None:
        if allow_empty:
            return {}
        raise InputError('the file is empty (expected a mapping)', source=source)
    if not isinstance(data, Mapping):
        raise InputError(f'expected a mapping at the top level, got {type(data).__name__}', source=source)
    check_tree(data, allow_nonfinite=allow_nonfinite, max_depth=max_depth, source=source)
    return dict(data)


def read_mapping(path: str | os.PathLike, *, fmt: str | None = None, max_bytes: int = DEFAULT_MAX_BYTES,
                 allow_nonfinite: bool = False, max_depth: int = DEFAULT_MAX_DEPTH,
                 allow_empty: bool = False, what: str = 'file') -> dict:
    """Read a YAML (default) or JSON (``.json`` suffix or ``fmt='json'``) file as a mapping.

    Raises :class:`InputError` (one line naming the file, and the field where known) for
    everything listed in the module docstring; never another exception type.
    """
    p = Path(os.fspath(path))
    source = str(p)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise InputError(f'no such {what}', source=source) from None
    except OSError as exc:
        raise InputError(f'cannot read {what}: {exc.strerror or exc}', source=source) from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f'not a regular file', source=source)
    if st.st_size > max_bytes:
        raise InputError(f'{what} is {st.st_size} bytes, more than the limit of {max_bytes}', source=source)
    try:
        with open(p, 'rb') as fh:
            raw = fh.read(max_bytes + 1)
    except OSError as exc:
        raise InputError(f'cannot read {what}: {exc.strerror or exc}', source=source) from None
    if len(raw) > max_bytes:
        raise InputError(f'{what} is more than the limit of {max_bytes} bytes', source=source)
    try:
        text = raw.decode('utf-8')
    except UnicodeDecodeError as exc:
        raise InputError(f'not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})',
                         source=source) from None
    if fmt is None:
        fmt = 'json' if p.suffix.lower() == '.json' else 'yaml'
    return parse_mapping(text, fmt=fmt, source=source, allow_nonfinite=allow_nonfinite,
                         max_depth=max_depth, allow_empty=allow_empty)
