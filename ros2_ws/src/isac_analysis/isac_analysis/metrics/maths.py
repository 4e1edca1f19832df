"""Plain arithmetic of the metrics: slot-weighted means, trapezoid averages, time below a
threshold, plan interpolation, JSON-friendly floats."""
from __future__ import annotations

import math
from typing import Any

import numpy as np

from isac_common.units import w_to_dbm


def slot_weighted_mean(start: np.ndarray, end: np.ndarray, values: np.ndarray) -> float:
    """Mean of per-slot ``values`` weighted by slot durations ``end - start``."""
    dur = np.asarray(end, float) - np.asarray(start, float)
    if dur.size == 0 or np.sum(dur) <= 0:
        raise ValueError('slots have no positive total duration')
    return float(np.sum(dur * np.asarray(values, float)) / np.sum(dur))


def trapezoid_average(t: np.ndarray, y: np.ndarray, horizon: float) -> float:
    """(1/horizon) * trapezoid integral of y(t) over the samples (sorted by t)."""
    order = np.argsort(t, kind='stable')
    t, y = np.asarray(t, float)[order], np.asarray(y, float)[order]
    if t.size < 2:
        raise ValueError('need at least two samples')
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / horizon)


def intervals_below(t: np.ndarray, g: np.ndarray, th: np.ndarray | float = 0.0) -> list[tuple[float, float]]:
    """Maximal intervals where g(t) < th(t), with g - th linear between samples (crossings
    located exactly on each sample interval)."""
    order = np.argsort(t, kind='stable')
    t = np.asarray(t, float)[order]
    d = (np.asarray(g, float) - np.broadcast_to(np.asarray(th, float), np.shape(g)))[order]
    out: list[tuple[float, float]] = []
    start = t[0] if len(t) and d[0] < 0 else None
    for i in range(len(t) - 1):
        a, b, dt = d[i], d[i + 1], t[i + 1] - t[i]
        if (a < 0) == (b < 0):
            continue
        cross = t[i] + dt * abs(a) / (abs(a) + abs(b)) if (abs(a) + abs(b)) > 0 else t[i]
        if a < 0:            # leaving the violation
            out.append((float(start), float(cross)))
            start = None
        else:                # entering it
            start = cross
    if start is not None:
        out.append((float(start), float(t[-1])))
    return out


def time_below(t: np.ndarray, g: np.ndarray, th: np.ndarray | float) -> float:
    """Total time g(t) < th(t) (see :func:`intervals_below`)."""
    if len(t) < 2:
        return 0.0
    return float(sum(b - a for a, b in intervals_below(t, g, th)))


def interpolate_plan(t_plan: np.ndarray, pos_plan: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Planned positions at times ``t`` (linear, per axis); NaN outside the plan."""
    out = np.full((len(t), pos_plan.shape[1]), np.nan)
    inside = (t >= t_plan[0] - 1e-9) & (t <= t_plan[-1] + 1e-9)
    for k in range(pos_plan.shape[1]):
        out[inside, k] = np.interp(t[inside], t_plan, pos_plan[:, k])
    return out


def to_dbm(w: float | np.ndarray) -> Any:
    return w_to_dbm(w)


def _f(x: Any) -> float | None:
    """JSON-friendly float: None for missing/NaN/inf."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None
