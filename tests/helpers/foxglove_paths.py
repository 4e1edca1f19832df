"""Evaluating a Foxglove layout's plot series on a bag, written here from Foxglove's documented
rules (not the product's analysis code): a series is a message path ``/topic.field.sub[i]`` with an
optional ``.@norm`` (Euclidean norm of a vector object); its points are ordered by the series'
``timestampMethod``: ``receiveTime`` is the message's log time in a recording, ``headerStamp`` its
``header.stamp``. The bag is decoded with mcap_ros2."""
from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any, Iterator

_TOKEN = re.compile(r'\.([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]|\.@norm')


def plot_series(layout: dict) -> Iterator[tuple[str, str, dict]]:
    """(panel id, panel title, series config) of every Plot panel of the layout."""
    for panel_id, config in layout['configById'].items():
        if panel_id.startswith('Plot!'):
            for series in config.get('paths', []):
                yield panel_id, config.get('title', ''), series


def split_path(path: str) -> tuple[str, list[Any]]:
    """('/topic', [field names, int indexes, '@norm']) of a message path."""
    dot = path.index('.')
    topic, rest = path[:dot], path[dot:]
    steps: list[Any] = []
    pos = 0
    while pos < len(rest):
        m = _TOKEN.match(rest, pos)
        assert m is not None, f'unsupported message path {path!r} at {rest[pos:]!r}'
        if m.group(0) == '.@norm':
            steps.append('@norm')
        elif m.group(1) is not None:
            steps.append(m.group(1))
        else:
            steps.append(int(m.group(2)))
        pos = m.end()
    return topic, steps


def evaluate(msg: Any, steps: list[Any]) -> float | None:
    value = msg
    for step in steps:
        if step == '@norm':
            value = math.sqrt(sum(float(getattr(value, k)) ** 2 for k in ('x', 'y', 'z')))
        elif isinstance(step, int):
            if step >= len(value):
                return None
            value = value[step]
        else:
            value = getattr(value, step)
    return float(value) if isinstance(value, (int, float)) and math.isfinite(float(value)) else None


def series_points(mcap: Path, series: dict, t_min_ns: int, t_max_ns: int) -> int:
    """Points of one series inside [t_min_ns, t_max_ns] on the series' own time base."""
    from mcap_ros2.reader import read_ros2_messages
    topic, steps = split_path(series['value'])
    method = series.get('timestampMethod', 'receiveTime')
    n = 0
    for m in read_ros2_messages(str(mcap), topics=[topic]):
        if method == 'receiveTime':
            t = m.log_time_ns
        elif method == 'headerStamp':
            stamp = m.ros_msg.header.stamp
            t = stamp.sec * 1_000_000_000 + stamp.nanosec
        else:
            raise AssertionError(f'timestampMethod {method!r} not evaluated by this test')
        if t_min_ns <= t <= t_max_ns and evaluate(m.ros_msg, steps) is not None:
            n += 1
    return n
