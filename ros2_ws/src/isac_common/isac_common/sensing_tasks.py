"""Sensing tasks (beyond the paper, issue 26): sets of ground points whose received beam-pattern
gain (12) must reach a threshold over a time window, added and removed while the vehicle flies.

Plain module (no rclpy): the planner (owner: validation, reachability, the task set), the
beamformer (the points its beams must serve in a slot), the sensing monitor and the metrics share it.

Rules, stated once here:

- **Task 0** is the scenario's own sensing points and thresholds over [0, T] (:func:`scenario_task`);
  it cannot be removed and its window has no adoption delay (it is known before take-off).
- **Rectangle sampling** (:func:`rectangle_points`): a side of length L is cut into
  n = ceil(L / s) equal intervals of L / n <= s (s the requested spacing, 0 < s <= 8 m), giving
  n + 1 samples per side with both ends included, so the four corners are always points and no
  two neighbours are farther apart than s along x or y. The grid is row-major (y rows, x fastest).
- **Effective window** of a task requested at plan time r (:meth:`SensingTask.effective_window`):
  [max(start, r + 2 slot durations), end] (issue 26, item 5): the planner answers within one
  slot and the beams adopt it at a slot boundary not yet entered.
- **Times of a request**: a start before the request time is accepted and clipped by the effective
  window (the record keeps the start asked for); an end after the horizon T, an end at or before
  the start, or an effective window that is empty (the end falls before r + 2 slots) is refused.
- **Sizes**: a task may have at most ``Limits.max_targets`` points, and the active tasks of any
  slot together at most ``Limits.max_targets`` (the slot's beams are one scenario's targets).
- **Reachability** (:func:`reachability_refusal`): the largest gain (12) any beam can give at a
  point q at time t is P_max N / d_min(t)^alpha (all of P_max in one beam steered at q, so
  b^H S b <= ||b||^2 tr S = N P_max; (12) has no beta_0), with d_min(t) the 3-D distance from q to
  the closest position the vehicle can still hold at t: within V_max (t - now) of its current
  position and within V_max (T - t) of p_F, at altitude H. A task whose threshold is above that
  bound at any of its points at any sampled time of its window is refused.

A refusal is a :class:`TaskRefused` (an :class:`isac_common.errors.InputError`) whose ``str`` is
one line giving the reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Sequence

import numpy as np

from .errors import InputError
from .limits import DEFAULT_LIMITS, Limits
from .units import dbm_to_w, w_to_dbm

__all__ = ['MAX_GRID_SPACING_M', 'ADOPTION_DELAY_SLOTS', 'SensingTask', 'TaskRefused', 'scenario_task',
           'rectangle_points', 'rectangle_count', 'task_from_request', 'targets_for_slot', 'active_points',
           'active_in_slot', 'best_gain_bound_w', 'closest_reachable_distance', 'reachability_refusal',
           'slot_union_refusal']

MAX_GRID_SPACING_M = 8.0      # largest rectangle grid spacing a request may ask for [m]
ADOPTION_DELAY_SLOTS = 2      # the effective window starts at most this many slots after the request
REACH_TIME_SAMPLES = 64       # sampled times of a window in the reachability test (plus its ends)


class TaskRefused(InputError):
    """A sensing-task request refused; ``str`` is the one-line reason."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail, source='sensing task')


@dataclass(frozen=True, eq=False)
class SensingTask:
    """One sensing task: ``points`` (K, 2) [m], ``thresholds_w`` (K,) Theta^th [W] (eq. (22a)),
    required over [start_s, end_s] (plan time) from its effective window on; requested at
    ``request_s``. Task 0 (the scenario's) may have per-point thresholds, a requested task has one."""

    task_id: int
    points: np.ndarray
    thresholds_w: np.ndarray
    start_s: float
    end_s: float
    request_s: float
    description: str = ''

    @property
    def num_points(self) -> int:
        return int(self.points.shape[0])

    @property
    def threshold_w(self) -> float:
        """The task's threshold (the largest of its points': the one a message carries)."""
        return float(np.max(self.thresholds_w))

    def effective_window(self, slot_duration_s: float) -> tuple[float, float]:
        """[max(start, request + 2 slots), end] (issue 26 item 5); task 0: [start, end]."""
        if self.task_id == 0:
            return float(self.start_s), float(self.end_s)
        return max(float(self.start_s), float(self.request_s) + ADOPTION_DELAY_SLOTS * slot_duration_s), float(self.end_s)

    def first_slot(self, slot_duration_s: float, num_slots: int) -> int:
        """The slot containing the start of the effective window (the adoption boundary reported)."""
        lo, _ = self.effective_window(slot_duration_s)
        return max(0, min(int(math.floor(lo / slot_duration_s + 1e-9)), num_slots - 1))


def scenario_task(scn: Any) -> SensingTask:
    """Task 0: the scenario's targets and thresholds over [0, T]."""
    return SensingTask(0, np.asarray(scn.targets, float).reshape(-1, 2).copy(),
                       np.asarray(scn.gain_thresholds_w, float).copy(), 0.0, float(scn.horizon_s), 0.0,
                       f'the scenario\'s sensing points ({scn.num_targets})')


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not isinstance(v, (int, float, np.integer, np.floating)) or isinstance(v, bool) or not math.isfinite(float(v)):
            raise TaskRefused(f'{name} must be finite, got {v!r}')


def rectangle_count(size_x_m: float, size_y_m: float, spacing_m: float) -> int:
    """Points of the rectangle grid (module docstring), computed without building it."""
    return (math.ceil(size_x_m / spacing_m - 1e-9) + 1) * (math.ceil(size_y_m / spacing_m - 1e-9) + 1)


def rectangle_points(center: Sequence[float], size_x_m: float, size_y_m: float,
                     spacing_m: float = MAX_GRID_SPACING_M) -> np.ndarray:
    """Grid of a rectangle centred at ``center`` (module docstring: n = ceil(L / s) intervals per
    side, corners included), shape (K, 2), row-major (x fastest)."""
    def side(c: float, length: float) -> np.ndarray:
        n = math.ceil(length / spacing_m - 1e-9)      # 1e-9: 40 / 8 is 5 intervals, not 6
        return c - 0.5 * length + np.arange(n + 1) * (length / n)
    xs, ys = side(float(center[0]), size_x_m), side(float(center[1]), size_y_m)
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def task_from_request(task_id: int, center: Sequence[float], size_x_m: float, size_y_m: float,
                      spacing_m: float, points: Sequence[Sequence[float]], threshold_dbm: float,
                      start_s: float, end_s: float, *, now_s: float, horizon_s: float,
                      slot_duration_s: float, active_ids: Iterable[int] = (),
                      limits: Limits = DEFAULT_LIMITS) -> SensingTask:
    """The task of an add request, or :class:`TaskRefused` with the reason (bad values, id, sizes,
    times; module docstring). ``center``/``points`` are (x, y) [m]; a rectangle when ``size_x_m``
    or ``size_y_m`` is non-zero, else the list ``points``. Sizes are checked before any array is built."""
    if isinstance(task_id, bool) or not isinstance(task_id, (int, np.integer)) or task_id < 0:
        raise TaskRefused(f'task_id must be a non-negative integer, got {task_id!r}')
    if task_id == 0:
        raise TaskRefused('task_id 0 is the scenario\'s own sensing area')
    if int(task_id) in set(int(i) for i in active_ids):
        raise TaskRefused(f'task_id {task_id} is in use')
    _finite('the threshold', threshold_dbm)
    _finite('start_s / end_s', start_s, end_s)
    _finite('the rectangle size', size_x_m, size_y_m)
    cap = limits.max_targets
    if size_x_m != 0.0 or size_y_m != 0.0:
        _finite('the rectangle centre', *center[:2])
        _finite('grid_spacing_m', spacing_m)
        if size_x_m <= 0.0 or size_y_m <= 0.0:
            raise TaskRefused(f'the rectangle must have a positive area, got {size_x_m:g} m x {size_y_m:g} m')
        if not 0.0 < spacing_m <= MAX_GRID_SPACING_M:
            raise TaskRefused(f'grid_spacing_m must be in (0, {MAX_GRID_SPACING_M:g}] m, got {spacing_m:g}')
        if size_x_m / spacing_m > cap or size_y_m / spacing_m > cap or rectangle_count(size_x_m, size_y_m, spacing_m) > cap:
            n = rectangle_count(size_x_m, size_y_m, spacing_m) if max(size_x_m, size_y_m) / spacing_m < 1e7 else math.inf
            raise TaskRefused(f'the rectangle has {n} grid points, over the limit max_targets = {cap}')
        pts = rectangle_points(center, size_x_m, size_y_m, spacing_m)
        desc = (f'rectangle {size_x_m:g} x {size_y_m:g} m at ({center[0]:g}, {center[1]:g}), '
                f'{spacing_m:g} m grid, {len(pts)} points')
    else:
        if len(points) == 0:
            raise TaskRefused('no points: give a rectangle (size_x_m, size_y_m > 0) or a list of points')
        if len(points) > cap:
            raise TaskRefused(f'{len(points)} points, over the limit max_targets = {cap}')
        for p in points:
            _finite('every point', *p[:2])
        pts = np.array([[float(p[0]), float(p[1])] for p in points])
        desc = f'points ({len(pts)})'
    if end_s <= start_s:
        raise TaskRefused(f'end_s {end_s:g} s is not after start_s {start_s:g} s')
    if end_s > horizon_s + 1e-9:
        raise TaskRefused(f'end_s {end_s:g} s is after the horizon T = {horizon_s:g} s')
    th = float(dbm_to_w(float(threshold_dbm)))
    if not math.isfinite(th) or th <= 0.0:
        raise TaskRefused(f'the threshold {threshold_dbm!r} dBm is not a finite positive power')
    task = SensingTask(int(task_id), pts, np.full(len(pts), th), float(start_s), float(end_s), float(now_s),
                       desc + f', {threshold_dbm:g} dBm')
    lo, hi = task.effective_window(slot_duration_s)
    if hi <= lo:
        raise TaskRefused(f'its window ends at {hi:g} s, before it can be served (from {lo:g} s: the request at '
                          f'{now_s:g} s plus {ADOPTION_DELAY_SLOTS} slots)')
    return task


# --------------------------------------------------------------------------- per slot
def active_in_slot(task: SensingTask, slot: int, slot_duration_s: float) -> bool:
    """Whether the effective window of ``task`` overlaps slot ``slot`` for a positive time."""
    lo, hi = task.effective_window(slot_duration_s)
    s0, s1 = slot * slot_duration_s, (slot + 1) * slot_duration_s
    return min(hi, s1) - max(lo, s0) > 1e-9


def active_points(tasks: Iterable[SensingTask], slot: int, slot_duration_s: float
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (J, 2), thresholds (J,), task ids (J,)) of the tasks active in ``slot``, in the order
    of ``tasks`` (task 0 first in a task set), points in each task's order."""
    act = [t for t in tasks if active_in_slot(t, slot, slot_duration_s)]
    if not act:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64)
    return (np.concatenate([t.points for t in act]), np.concatenate([t.thresholds_w for t in act]),
            np.concatenate([np.full(t.num_points, t.task_id, dtype=np.int64) for t in act]))


def targets_for_slot(tasks: Iterable[SensingTask], slot: int, scn: Any) -> tuple[np.ndarray, np.ndarray]:
    """The sensing points and thresholds (J, 2), (J,) the beams of ``slot`` must serve: the union of
    the tasks active in it; the scenario's targets if none is (no task message yet)."""
    pts, th, _ = active_points(tasks, slot, scn.slot_duration_s)
    if len(pts) == 0:
        return np.asarray(scn.targets, float), np.asarray(scn.gain_thresholds_w, float)
    return pts, th


def slot_union_refusal(tasks: Sequence[SensingTask], new: SensingTask, slot_duration_s: float,
                       num_slots: int, limits: Limits = DEFAULT_LIMITS) -> str:
    """'' if every slot's union of active points (with ``new``) is within ``Limits.max_targets``."""
    for s in range(num_slots):
        if not active_in_slot(new, s, slot_duration_s):
            continue
        n = sum(t.num_points for t in (*tasks, new) if active_in_slot(t, s, slot_duration_s))
        if n > limits.max_targets:
            return f'slot {s} would have {n} sensing points, over the limit max_targets = {limits.max_targets}'
    return ''


# --------------------------------------------------------------------------- reachability
def closest_reachable_distance(q: np.ndarray, c1: np.ndarray, r1: float, c2: np.ndarray, r2: float) -> Any:
    """Horizontal distance from ``q`` (2,) or each of (K, 2) to the intersection of the discs (c1, r1) and
    (c2, r2); inf if they do not intersect. The closest point is q itself, its projection on one disc
    lying in the other, or one of the two circle intersection points."""
    Q = np.asarray(q, float)
    single = Q.ndim == 1
    Q = Q.reshape(-1, 2)
    c1, c2 = np.asarray(c1, float), np.asarray(c2, float)
    d12 = float(np.linalg.norm(c2 - c1))
    best = np.full(len(Q), math.inf)
    if d12 <= r1 + r2 + 1e-9:
        for (ca, ra), (cb, rb) in (((c1, r1), (c2, r2)), ((c2, r2), (c1, r1))):
            v = Q - ca
            n = np.linalg.norm(v, axis=1)
            p = ca + v * (np.minimum(ra, n) / np.where(n > 0, n, 1.0))[:, None]   # q itself when inside
            ok = np.linalg.norm(p - cb, axis=1) <= rb + 1e-9
            best = np.where(ok, np.minimum(best, np.linalg.norm(Q - p, axis=1)), best)
        if d12 > 0 and d12 >= abs(r1 - r2) - 1e-9:       # the circles cross (or touch)
            a = (r1 * r1 - r2 * r2 + d12 * d12) / (2 * d12)
            h = math.sqrt(max(r1 * r1 - a * a, 0.0))
            e = (c2 - c1) / d12
            for sgn in (1.0, -1.0):
                p = c1 + a * e + sgn * h * np.array([-e[1], e[0]])
                best = np.minimum(best, np.linalg.norm(Q - p, axis=1))
    return float(best[0]) if single else best


def best_gain_bound_w(scn: Any, point: np.ndarray, t: float, now_s: float, position_now: np.ndarray) -> Any:
    """Largest received gain (12) any beam can give at ``point`` (2,) (or each of (K, 2)) at plan time ``t`` >= now: all of P_max
    steered at it, b^H S b <= N P_max, from the closest position reachable at t (module docstring)."""
    r1 = scn.v_max * max(t - now_s, 0.0)
    r2 = scn.v_max * max(scn.horizon_s - t, 0.0)
    dh = closest_reachable_distance(point, position_now, r1, scn.goal, r2)
    d2 = np.asarray(dh, float) ** 2 + scn.altitude ** 2            # inf where nothing is reachable: gain 0
    out = scn.p_max_w * scn.num_antennas / d2 ** (0.5 * scn.path_loss_exponent)
    return float(out) if np.ndim(out) == 0 else out


def reachability_refusal(task: SensingTask, scn: Any, now_s: float, position_now: np.ndarray) -> str:
    """'' if at every point and every sampled time of the task's effective window the bound of
    :func:`best_gain_bound_w` reaches the threshold, else the one-line reason (the worst case)."""
    lo, hi = task.effective_window(scn.slot_duration_s)
    lo = max(lo, now_s)
    times = np.linspace(lo, hi, REACH_TIME_SAMPLES + 1)
    worst = (math.inf, 0, 0.0, 0.0)
    for t in times:
        b = best_gain_bound_w(scn, task.points, float(t), now_s, position_now)
        r = b / task.thresholds_w
        j = int(np.argmin(r))
        if r[j] < worst[0]:
            worst = (float(r[j]), j, float(t), float(b[j]))
    if worst[0] >= 1.0:
        return ''
    r, j, t, b = worst
    q = task.points[j]
    return (f'out of reach of the power budget: at ({q[0]:g}, {q[1]:g}) at t = {t:.2f} s no beam gives more than '
            f'{float(w_to_dbm(b)):.2f} dBm (P_max N / d^alpha from the closest reachable position), '
            f'threshold {float(w_to_dbm(task.thresholds_w[j])):.2f} dBm')
