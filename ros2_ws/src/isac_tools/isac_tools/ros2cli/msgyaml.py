"""ROS messages <-> YAML in ros2cli's layout, and interface types found by name.

Layout (what ``ros2 topic echo`` and ``ros2 service call`` users parse): fields in
definition order as a block mapping, nested messages as nested mappings, sequences and
arrays (lists, ``array.array``, numpy arrays) as block lists of plain Python values,
floats as YAML floats (``.nan``, ``.inf``), ``bytes`` as a string of characters; with a
truncate length, longer sequences and strings end in ``'...'``.

Types: ``pkg/msg/Type``, ``pkg/srv/Type`` (or the short ``pkg/Type``) are looked up among
the interface packages registered in the ament index (``rosidl_interfaces`` resources
on ``AMENT_PREFIX_PATH``) and imported with importlib.
"""
from __future__ import annotations

import array
import importlib
import math
import sys
from collections import OrderedDict
from typing import Any

import yaml


class TypeNotFound(Exception):
    """An interface type name that cannot be resolved (message says why, one line)."""


class YamlMismatch(Exception):
    """Values that do not fit a message type (message names the field path)."""


# --------------------------------------------------------------------------- types
def interface_packages() -> dict[str, list[str]]:
    """Package -> its interface files (``msg/Name.msg``, ``srv/Name.srv``, ...) from the
    ament index."""
    from ament_index_python.packages import get_resource, get_resources
    out = {}
    for pkg in get_resources('rosidl_interfaces'):
        content, _ = get_resource('rosidl_interfaces', pkg)
        out[pkg] = [line.strip() for line in content.splitlines() if line.strip()]
    return out


def _split(name: str, kind: str) -> tuple[str, str]:
    parts = name.split('/')
    if len(parts) == 2:
        parts = [parts[0], kind, parts[1]]
    if len(parts) != 3 or not all(parts) or parts[1] != kind:
        raise TypeNotFound(f'The passed {"message" if kind == "msg" else "service"} type is invalid: '
                           f'{name!r} (expected pkg/{kind}/Type)')
    return parts[0], parts[2]


def get_interface(name: str, kind: str = 'msg') -> Any:
    """The Python class of ``pkg/msg/Type`` (``kind='msg'``) or ``pkg/srv/Type``
    (``kind='srv'``); raises :class:`TypeNotFound` with a one-line reason."""
    pkg, type_name = _split(name, kind)
    packages = interface_packages()
    if pkg not in packages:
        raise TypeNotFound(f'unknown {kind} type {name!r}: no interface package {pkg!r} installed '
                           f'(have: {", ".join(sorted(packages))})')
    files = packages[pkg]
    if not any(f.startswith(f'{kind}/{type_name}.') for f in files):
        have = sorted({f.split('/')[1].rsplit('.', 1)[0] for f in files if f.startswith(kind + '/')})
        raise TypeNotFound(f'unknown {kind} type {name!r}: package {pkg} has no {kind} {type_name!r} '
                           f'(have: {", ".join(have) or "none"})')
    try:
        cls = getattr(importlib.import_module(f'{pkg}.{kind}'), type_name)
    except (ImportError, AttributeError) as exc:
        raise TypeNotFound(f'{kind} type {name!r} is registered but cannot be imported: {exc}') from None
    if kind == 'srv' and not (hasattr(cls, 'Request') and hasattr(cls, 'Response')):
        raise TypeNotFound(f'{name!r} is not a service type')
    return cls


def type_name_of(cls_or_msg: Any) -> str:
    """``pkg/msg/Type`` of a message class or instance."""
    cls = cls_or_msg if isinstance(cls_or_msg, type) else type(cls_or_msg)
    module = cls.__module__.split('.')
    return f'{module[0]}/{module[1]}/{cls.__name__}'


# --------------------------------------------------------------------------- to YAML
def _is_message(value: Any) -> bool:
    return hasattr(value, '__slots__') and hasattr(value, 'get_fields_and_field_types')


def _convert(value: Any, truncate: int | None, no_arr: bool, no_str: bool) -> Any:
    if isinstance(value, bytes):
        text = ''.join(chr(c) for c in value)
        return text[:truncate] + '...' if truncate is not None and len(text) > truncate else text
    if isinstance(value, str):
        if no_str:
            return '<string length: <%d>>' % len(value)
        return value[:truncate] + '...' if truncate is not None and len(value) > truncate else value
    if _is_message(value):
        return message_to_ordereddict(value, truncate_length=truncate, no_arr=no_arr, no_str=no_str)
    if isinstance(value, (list, tuple, array.array)) or type(value).__name__ == 'ndarray':
        seq = value.tolist() if hasattr(value, 'tolist') and not isinstance(value, (list, tuple)) else list(value)
        if no_arr:
            return '<sequence type: %s, length: %d>' % (_elem_name(seq), len(seq))
        cut = truncate is not None and len(seq) > truncate
        items = [_convert(v, truncate, no_arr, no_str) for v in (seq[:truncate] if cut else seq)]
        return items + ['...'] if cut else items
    if hasattr(value, 'item') and not isinstance(value, (bool, int, float)):  # numpy scalar
        return value.item()
    return value


def _elem_name(seq: list) -> str:
    if not seq:
        return 'unknown'
    v = seq[0]
    return type_name_of(v) if _is_message(v) else type(v).__name__


def message_to_ordereddict(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                           no_str: bool = False) -> 'OrderedDict[str, Any]':
    """Fields of ``msg`` in definition order, values converted to plain Python."""
    out: OrderedDict[str, Any] = OrderedDict()
    for field in msg.get_fields_and_field_types():
        out[field] = _convert(getattr(msg, field), truncate_length, no_arr, no_str)
    return out


class _Dumper(yaml.SafeDumper):
    """SafeDumper that keeps OrderedDict order (like ros2cli's representer)."""


def _represent_ordereddict(dumper: yaml.SafeDumper, data: OrderedDict) -> yaml.Node:
    return dumper.represent_mapping('tag:yaml.org,2002:map', list(data.items()))


_Dumper.add_representer(OrderedDict, _represent_ordereddict)


def to_yaml(value: Any, flow_style: bool = False) -> str:
    """YAML text of an already converted value (as ros2cli dumps it: wide lines)."""
    return yaml.dump(value, Dumper=_Dumper, allow_unicode=True, width=sys.maxsize,
                     default_flow_style=flow_style)


def message_to_yaml(msg: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                    no_str: bool = False, flow_style: bool = False) -> str:
    """``msg`` as ros2cli prints it (without the ``---`` separator)."""
    return to_yaml(message_to_ordereddict(msg, truncate_length=truncate_length, no_arr=no_arr,
                                          no_str=no_str), flow_style)


def value_to_text(value: Any, *, truncate_length: int | None = None, no_arr: bool = False,
                  no_str: bool = False, flow_style: bool = False) -> str:
    """A field value (message, sequence or scalar) as ``topic echo --field`` prints it."""
    conv = _convert(value, truncate_length, no_arr, no_str)
    if isinstance(conv, (dict, list)):
        return to_yaml(conv, flow_style).rstrip('\n')
    if isinstance(conv, float):
        return repr(conv) if math.isfinite(conv) else to_yaml(conv).split('\n')[0]
    return str(conv)


def get_field(msg: Any, path: str) -> Any:
    """``a.b.c`` of ``msg`` (list indices allowed: ``slots.0.status``)."""
    value = msg
    for part in [p for p in path.split('.') if p]:
        if _is_message(value):
            if part not in value.get_fields_and_field_types():
                raise YamlMismatch(f"Invalid field '{path}': {type_name_of(value)} has no field "
                                   f"{part!r} (fields: {', '.join(value.get_fields_and_field_types())})")
            value = getattr(value, part)
        elif part.lstrip('-').isdigit() and hasattr(value, '__len__'):
            try:
                value = value[int(part)]
            except IndexError:
                raise YamlMismatch(f"Invalid field '{path}': index {part} out of range "
                                   f"(length {len(value)})") from None
        else:
            raise YamlMismatch(f"Invalid field '{path}': {part!r} is not a field of a message")
    return value


# --------------------------------------------------------------------------- from YAML
def parse_yaml(text: str) -> Any:
    """``yaml.safe_load`` with a one-line error."""
    try:
        return yaml.safe_load(text) if text.strip() else {}
    except yaml.YAMLError as exc:
        first = ' '.join(str(exc).split())
        raise YamlMismatch(f'invalid YAML: {first}') from None


_FLOATS = {'float', 'double', 'long double'}
_INTS = {'octet', 'uint8', 'int8', 'uint16', 'int16', 'uint32', 'int32', 'uint64', 'int64',
         'char', 'wchar'}


def _element_class(slot_type: Any) -> Any:
    """The Python class of a NamespacedType (``rosidl_parser.definition``)."""
    return getattr(importlib.import_module('.'.join(slot_type.namespaces)), slot_type.name)


def _scalar(value: Any, slot_type: Any, where: str) -> Any:
    from rosidl_parser import definition as d
    if isinstance(slot_type, d.BasicType):
        t = slot_type.typename
        if t == 'boolean':
            if isinstance(value, bool):
                return value
            raise YamlMismatch(f'{where}: expected a boolean, got {value!r}')
        if t in _FLOATS:
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return float(value)
            raise YamlMismatch(f'{where}: expected a number ({t}), got {value!r}')
        if t in _INTS:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
            if t in ('char', 'octet') and isinstance(value, str) and len(value) == 1:
                return ord(value) if t == 'octet' else value
            raise YamlMismatch(f'{where}: expected an integer ({t}), got {value!r}')
    if isinstance(slot_type, (d.AbstractString, d.AbstractWString)):
        if isinstance(value, (dict, list)):
            raise YamlMismatch(f'{where}: expected a string, got {value!r}')
        return value if isinstance(value, str) else str(value)
    if isinstance(slot_type, d.NamespacedType):
        cls = _element_class(slot_type)
        msg = cls()
        set_message_fields(msg, value, where)
        return msg
    raise YamlMismatch(f'{where}: unsupported field type {type(slot_type).__name__}')


def set_message_fields(msg: Any, values: Any, where: str | None = None) -> Any:
    """Set the fields of ``msg`` from a mapping (as parsed from YAML), recursively.

    Unknown fields, wrong value kinds, out-of-range integers and bad sequence lengths
    raise :class:`YamlMismatch` naming the field path; fields not given keep their
    defaults. Returns ``msg``.
    """
    from rosidl_parser import definition as d
    where = where or type_name_of(msg)
    if values is None:
        return msg
    if not isinstance(values, dict):
        raise YamlMismatch(f'{where}: expected a mapping of fields for {type_name_of(msg)}, got {values!r}')
    fields = list(msg.get_fields_and_field_types())
    slot_types = dict(zip(fields, msg.SLOT_TYPES))
    for key, value in values.items():
        path = f'{where}.{key}'
        if key not in slot_types:
            raise YamlMismatch(f"{type_name_of(msg)} has no field {key!r} (at {path}; fields: "
                               f"{', '.join(fields)})")
        st = slot_types[key]
        if isinstance(st, d.AbstractNestedType):
            if not isinstance(value, list):
                raise YamlMismatch(f'{path}: expected a list, got {value!r}')
            if isinstance(st, d.Array) and len(value) != st.size:
                raise YamlMismatch(f'{path}: expected exactly {st.size} elements, got {len(value)}')
            if isinstance(st, d.BoundedSequence) and len(value) > st.maximum_size:
                raise YamlMismatch(f'{path}: at most {st.maximum_size} elements, got {len(value)}')
            converted = [_scalar(v, st.value_type, f'{path}[{i}]') for i, v in enumerate(value)]
        else:
            converted = _scalar(value, st, path)
        try:
            setattr(msg, key, converted)
        except (AssertionError, ValueError, TypeError, OverflowError) as exc:
            reason = ' '.join(str(exc).split()) or type(exc).__name__
            raise YamlMismatch(f'{path}: {reason}') from None
    return msg


def message_from_yaml(cls: Any, text: str) -> Any:
    """A new ``cls`` filled from YAML text (``'{a: 1, b: {c: 2}}'``)."""
    return set_message_fields(cls(), parse_yaml(text))
