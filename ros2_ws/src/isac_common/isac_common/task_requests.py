"""A mission's file of sensing tasks sent at run time (``isac mission --tasks FILE``, issue 26).

The file is ``tasks: [...]``; each entry holds the fields of an ``AddSensingTask`` request
(``task_id``, ``center: [x, y]`` with ``size_x_m``/``size_y_m``/``grid_spacing_m``, or
``points: [[x, y], ...]``; ``gain_threshold_dbm``, ``start_s``, ``end_s``) plus ``at_s``, the plan
time at which the world node sends it to ``isac/sensing/add_task``. Read with the project's one
file reader (:func:`isac_common.files.read_mapping`); refused here (one :class:`InputError` line
naming the file and the field) only for what is not a request at all: unknown or missing fields,
non-numbers, a negative ``at_s``, a repeated ``task_id`` or id 0 (the scenario's area), a rectangle
and points together or neither. Whether the vehicle can serve a task (power budget, window,
spacing <= 8 m) is the planner's answer, not the file's: such a request is sent and refused with
its reason. Plain module (no rclpy).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any

from .errors import InputError
from .files import read_mapping

MAX_TASKS = 100              # requests in one file
MAX_POINTS = 10_000          # explicit points of one request (the planner refuses what it cannot hold)
REQUIRED = ('task_id', 'at_s', 'gain_threshold_dbm', 'start_s', 'end_s')
RECTANGLE = ('center', 'size_x_m', 'size_y_m')
OPTIONAL = ('grid_spacing_m', 'points')
DEFAULT_GRID_SPACING_M = 8.0     # the AddSensingTask.srv default


@dataclass(frozen=True)
class TaskRequest:
    """One AddSensingTask request of the file and the plan time ``at_s`` it is sent at."""

    task_id: int
    at_s: float
    gain_threshold_dbm: float
    start_s: float
    end_s: float
    center: tuple[float, float] = (0.0, 0.0)
    size_x_m: float = 0.0
    size_y_m: float = 0.0
    grid_spacing_m: float = DEFAULT_GRID_SPACING_M
    points: tuple[tuple[float, float], ...] = field(default_factory=tuple)

    @property
    def is_rectangle(self) -> bool:
        return not self.points


def _number(v: Any, where: str) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise InputError(f'must be a finite number, not {v!r}', field=where)
    return float(v)


def _xy(v: Any, where: str) -> tuple[float, float]:
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise InputError(f'must be [x, y], not {v!r}'[:120], field=where)
    return _number(v[0], where), _number(v[1], where)


def _entry(e: Any, i: int) -> TaskRequest:
    where = f'tasks[{i}]'
    if not isinstance(e, dict):
        raise InputError('must be a mapping of AddSensingTask fields plus at_s', field=where)
    unknown = sorted(set(e) - set(REQUIRED) - set(RECTANGLE) - set(OPTIONAL))
    if unknown:
        raise InputError(f'unknown field {unknown[0]!r} (fields: {", ".join(REQUIRED + RECTANGLE + OPTIONAL)})',
                         field=where)
    missing = [k for k in REQUIRED if k not in e]
    if missing:
        raise InputError(f'missing {missing[0]!r}', field=where)
    tid = e['task_id']
    if isinstance(tid, bool) or not isinstance(tid, int) or not 0 < tid < 2 ** 32:
        raise InputError(f'must be an integer in 1..2^32-1 (0 is the scenario\'s area), not {tid!r}',
                         field=f'{where}.task_id')
    at = _number(e['at_s'], f'{where}.at_s')
    if at < 0:
        raise InputError(f'must be >= 0 (a plan time), not {at:g}', field=f'{where}.at_s')
    vals = {k: _number(e[k], f'{where}.{k}') for k in ('gain_threshold_dbm', 'start_s', 'end_s')}
    rect = [k for k in RECTANGLE if k in e]
    has_points = 'points' in e
    if has_points == bool(rect):
        raise InputError('give either a rectangle (center, size_x_m, size_y_m) or points, not '
                         + ('both' if has_points else 'neither'), field=where)
    if has_points:
        if 'grid_spacing_m' in e:
            raise InputError('grid_spacing_m belongs to a rectangle, not to points', field=where)
        pts = e['points']
        if not isinstance(pts, list) or not pts or len(pts) > MAX_POINTS:
            raise InputError(f'must be a list of 1..{MAX_POINTS} points [x, y]', field=f'{where}.points')
        return TaskRequest(tid, at, points=tuple(_xy(p, f'{where}.points[{j}]') for j, p in enumerate(pts)), **vals)
    if len(rect) != len(RECTANGLE):
        raise InputError(f'a rectangle needs {", ".join(RECTANGLE)}', field=where)
    spacing = _number(e.get('grid_spacing_m', DEFAULT_GRID_SPACING_M), f'{where}.grid_spacing_m')
    return TaskRequest(tid, at, center=_xy(e['center'], f'{where}.center'),
                       size_x_m=_number(e['size_x_m'], f'{where}.size_x_m'),
                       size_y_m=_number(e['size_y_m'], f'{where}.size_y_m'), grid_spacing_m=spacing, **vals)


def parse_task_requests(body: Any) -> list[TaskRequest]:
    """The requests of a ``{tasks: [...]}`` mapping, in the order they are sent (by ``at_s``,
    the file's order among equal times)."""
    if not isinstance(body, dict) or set(body) != {'tasks'}:
        raise InputError("must be a mapping with the one key 'tasks'")
    entries = body['tasks']
    if not isinstance(entries, list) or not 0 < len(entries) <= MAX_TASKS:
        raise InputError(f'must be a list of 1..{MAX_TASKS} tasks', field='tasks')
    reqs = [_entry(e, i) for i, e in enumerate(entries)]
    seen: dict[int, int] = {}
    for i, r in enumerate(reqs):
        if r.task_id in seen:
            raise InputError(f'task_id {r.task_id} repeats tasks[{seen[r.task_id]}]', field=f'tasks[{i}].task_id')
        seen[r.task_id] = i
    return sorted(reqs, key=lambda r: r.at_s)   # stable: the file's order among equal times


def load_task_requests(path: str | os.PathLike) -> list[TaskRequest]:
    """The requests of the tasks file ``path`` (:class:`InputError`, one line naming it, if bad)."""
    try:
        return parse_task_requests(read_mapping(path, what='tasks file'))
    except InputError as exc:
        raise exc.with_source(os.fspath(path)) from None
