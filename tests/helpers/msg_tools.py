"""Fill any ROS message with seeded random values through rosidl introspection, and list
the isac_msgs types (test-local helpers)."""
from __future__ import annotations

import importlib
import random
from typing import Any

ISAC_MSG_TYPES = ['Scenario', 'SlotBeamforming', 'BeamformingSchedule', 'ControlProfile',
                  'Waypoints', 'PlannerStatus', 'BeamPatternGain', 'CommRates',
                  'ControlInput', 'FlightStatus']


def msg_class(name: str) -> Any:
    return getattr(importlib.import_module('isac_msgs.msg'), name)


def _nested_class(type_str: str) -> Any:
    pkg, name = type_str.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


_PRIMS = {'double': 'f', 'float': 'f', 'boolean': 'b', 'string': 's', 'uint32': 'u',
          'int32': 'i', 'int64': 'i', 'uint64': 'u', 'uint8': 'u8', 'int8': 'i8',
          'uint16': 'u16', 'int16': 'i16', 'octet': 'u8', 'char': 'u8'}


def _value(kind: str, rng: random.Random) -> Any:
    if kind == 'f':
        return rng.uniform(-1e3, 1e3)
    if kind == 'b':
        return rng.random() < 0.5
    if kind == 's':
        return ''.join(rng.choice('abcdefghij_ ') for _ in range(rng.randint(0, 12)))
    if kind == 'u':
        return rng.randint(0, 2**31)
    if kind == 'i':
        return rng.randint(-2**30, 2**30)
    return rng.randint(0, 100)


def fill(msg: Any, rng: random.Random, depth: int = 0) -> Any:
    """Set every field of ``msg`` to a random value (sequences of 0-4 elements)."""
    for field, type_str in msg.get_fields_and_field_types().items():
        seq = type_str.startswith('sequence<')
        base = type_str[len('sequence<'):-1] if seq else type_str
        if base.startswith('string'):
            base = 'string'
        if base in _PRIMS:
            kind = _PRIMS[base]
            value = [_value(kind, rng) for _ in range(rng.randint(0, 4))] if seq else _value(kind, rng)
        elif base == 'builtin_interfaces/Time':
            value = _nested_class(base)(sec=rng.randint(0, 2**30), nanosec=rng.randint(0, 10**9 - 1))
        else:
            cls = _nested_class(base)
            value = [fill(cls(), rng, depth + 1) for _ in range(rng.randint(1, 3))] if seq \
                else fill(cls(), rng, depth + 1)
        setattr(msg, field, value)
    return msg
