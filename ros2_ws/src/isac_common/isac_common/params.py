"""A node's ROS parameters as data: name, default, description and read-only flag, one
:class:`Param` each (no rclpy here: :func:`isac_common.node_runtime.declare` declares a table with
its descriptors).  Each node keeps its table in a plain module beside it, so that a node file only
wires, and tests/test_architecture.py compares the defaults with the mission config."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Iterable, Optional


@dataclass(frozen=True)
class Param:
    """One ROS parameter: ``int_range`` (from, to) becomes the descriptor's integer_range."""
    name: str
    default: Any
    description: str
    read_only: bool = False
    int_range: Optional[tuple[int, int]] = None


def read_only(triples: Iterable[tuple[str, Any, str]]) -> list[Param]:
    """Read-only parameters from ``(name, default, description)`` triples (``Settings.parameters()``)."""
    return [Param(name, default, text, read_only=True) for name, default, text in triples]


def defaults(params: Iterable[Param]) -> dict[str, Any]:
    """name -> default of a table."""
    return {p.name: p.default for p in params}
