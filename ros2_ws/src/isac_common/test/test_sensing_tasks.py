"""Sensing tasks (issue 26): the rectangle grid, request validation, the effective window, the
per-slot union and the reachability bound, against hand computations."""
from __future__ import annotations

import math

import numpy as np
import pytest

from isac_common import sensing_tasks as st
from isac_common.scenario import load_scenario

QUICK = load_scenario('quick')
DUR = QUICK.slot_duration_s          # 1 s


def request(**kw):
    args = dict(task_id=3, center=(560.0, 470.0), size_x_m=40.0, size_y_m=20.0, spacing_m=8.0, points=[],
                threshold_dbm=-40.0, start_s=2.0, end_s=10.0)
    args.update(kw)
    ctx = dict(now_s=kw.pop('now_s', 1.0), horizon_s=QUICK.horizon_s, slot_duration_s=DUR, active_ids=[0])
    for k in ('now_s',):
        args.pop(k, None)
    return st.task_from_request(**args, **ctx)


def test_rectangle_grid_spacing_and_corners() -> None:
    pts = st.rectangle_points((560.0, 470.0), 40.0, 20.0, 8.0)
    xs, ys = np.unique(pts[:, 0]), np.unique(pts[:, 1])
    # 40 / 8 = 5 intervals (6 columns), 20 / 8 -> ceil 2.5 = 3 intervals of 6.67 m (4 rows)
    np.testing.assert_allclose(xs, [540, 548, 556, 564, 572, 580])
    np.testing.assert_allclose(ys, [460, 460 + 20 / 3, 460 + 40 / 3, 480])
    assert len(pts) == 24 == st.rectangle_count(40.0, 20.0, 8.0)
    for corner in ((540, 460), (580, 460), (540, 480), (580, 480)):
        assert np.any(np.all(np.isclose(pts, corner), axis=1)), corner
    assert np.max(np.diff(xs)) <= 8.0 + 1e-12 and np.max(np.diff(ys)) <= 8.0 + 1e-12
    # a side shorter than the spacing: its two ends only
    assert len(st.rectangle_points((0, 0), 3.0, 3.0, 8.0)) == 4


@pytest.mark.parametrize('kw, words', [
    (dict(center=(math.nan, 470.0)), 'centre must be finite'),
    (dict(points=[(1.0, math.inf)], size_x_m=0.0, size_y_m=0.0), 'every point must be finite'),
    (dict(threshold_dbm=math.nan), 'threshold must be finite'),
    (dict(threshold_dbm=math.inf), 'threshold must be finite'),
    (dict(size_y_m=0.0), 'positive area'),
    (dict(size_x_m=-5.0), 'positive area'),
    (dict(spacing_m=0.0), 'grid_spacing_m'),
    (dict(spacing_m=8.5), 'grid_spacing_m'),
    (dict(start_s=5.0, end_s=4.0), 'not after start_s'),
    (dict(start_s=5.0, end_s=5.0), 'not after start_s'),
    (dict(end_s=10.5), 'after the horizon'),
    (dict(end_s=math.nan), 'must be finite'),
    (dict(task_id=0), 'task_id 0'),
    (dict(end_s=2.5, now_s=1.0), 'before it can be served'),
    (dict(size_x_m=800.0, size_y_m=800.0, spacing_m=8.0), 'over the limit max_targets'),
    (dict(size_x_m=1e300, size_y_m=1.0, spacing_m=8.0), 'over the limit max_targets'),
    (dict(points=[(float(i), 0.0) for i in range(10_000)], size_x_m=0.0, size_y_m=0.0), '10000 points, over the limit'),
    (dict(points=[], size_x_m=0.0, size_y_m=0.0), 'no points'),
])
def test_bad_requests_are_refused_with_a_reason(kw, words) -> None:
    with pytest.raises(st.TaskRefused) as e:
        request(**kw)
    assert words in str(e.value) and '\n' not in str(e.value)


def test_an_id_in_use_is_refused() -> None:
    with pytest.raises(st.TaskRefused, match='in use'):
        st.task_from_request(5, (560, 470), 40, 20, 8, [], -40, 2, 10, now_s=0, horizon_s=10, slot_duration_s=1,
                             active_ids=[0, 5])


def test_effective_window_and_start_before_request_is_clipped() -> None:
    t = request(start_s=0.0, now_s=3.4)            # start before the request: accepted, clipped
    assert t.effective_window(DUR) == pytest.approx((5.4, 10.0))
    assert t.first_slot(DUR, QUICK.num_slots) == 5
    late = request(start_s=8.0, now_s=1.0)
    assert late.effective_window(DUR) == (8.0, 10.0)
    zero = st.scenario_task(QUICK)
    assert zero.effective_window(DUR) == (0.0, 10.0) and zero.num_points == QUICK.num_targets


def test_union_per_slot() -> None:
    zero = st.scenario_task(QUICK)
    t = request(start_s=0.0, now_s=3.4)            # window [5.4, 10]
    pts4, _ = st.targets_for_slot([zero, t], 4, QUICK)
    pts5, th5 = st.targets_for_slot([zero, t], 5, QUICK)
    assert len(pts4) == QUICK.num_targets and len(pts5) == QUICK.num_targets + t.num_points
    np.testing.assert_array_equal(pts5[:QUICK.num_targets], QUICK.targets)   # task 0 first
    np.testing.assert_allclose(th5[QUICK.num_targets:], 1e-7)
    # no task at all (no task message yet): the scenario's targets
    pts, th = st.targets_for_slot([], 3, QUICK)
    np.testing.assert_array_equal(pts, QUICK.targets)


def test_closest_reachable_distance_hand_cases() -> None:
    # discs (0,0) r 10 and (30,0) r 25 intersect; q = (0, 40): the closest point of the intersection
    # is where the circles cross: a = (100 - 625 + 900) / 60 = 6.25, h = sqrt(100 - 39.0625)
    h = math.sqrt(100 - 6.25 ** 2)
    expect = math.hypot(6.25, 40 - h)
    assert st.closest_reachable_distance(np.array([0, 40.0]), np.zeros(2), 10, np.array([30.0, 0]), 25) == pytest.approx(expect)
    # q inside both: 0; q near disc 1's far side and inside disc 2: projection on disc 1
    assert st.closest_reachable_distance(np.array([5.0, 0]), np.zeros(2), 10, np.array([30.0, 0]), 25) == 0.0
    assert st.closest_reachable_distance(np.array([100.0, 0]), np.zeros(2), 200, np.array([30.0, 0]), 25) == pytest.approx(45.0)
    # the same cases at once (the array form the reachability test uses)
    qs = np.array([[0, 40.0], [5.0, 0], [100.0, 0]])
    np.testing.assert_allclose(st.closest_reachable_distance(qs, np.zeros(2), 10, np.array([30.0, 0]), 25)[:2],
                               [expect, 0.0])
    # disjoint discs: nothing reachable
    assert st.closest_reachable_distance(np.zeros(2), np.zeros(2), 1, np.array([10.0, 0]), 1) == math.inf


def test_best_gain_bound_against_a_hand_computation() -> None:
    # now = 2 s at (450, 525); at t = 3 s the vehicle is within 30 m of it and within 210 m of the goal
    # (550, 525): a point at (450, 600) is 75 m away, the closest reachable position 45 m from it
    b = st.best_gain_bound_w(QUICK, np.array([450.0, 600.0]), 3.0, 2.0, np.array([450.0, 525.0]))
    assert b == pytest.approx(0.5 * 12 / (45.0 ** 2 + 100.0 ** 2))


def test_threshold_above_reach_is_refused_and_a_reachable_one_is_not() -> None:
    # best case at any point: the vehicle overhead, d = H = 100 m: 0.5 * 12 / 1e4 = 6e-4 W = -2.2 dBm
    high = request(threshold_dbm=0.0)
    why = st.reachability_refusal(high, QUICK, 1.0, QUICK.start)
    assert 'out of reach of the power budget' in why
    ok = request(threshold_dbm=-40.0)
    assert st.reachability_refusal(ok, QUICK, 1.0, QUICK.start) == ''
    # far away: at t = 5 s the vehicle is within 240 m of p_F = (550, 525), the rectangle's nearest
    # point (8580, 460) more than 7.7 km from there: 6 / d^2 < 1e-7 needs d > 7746 m
    far = request(center=(8600.0, 470.0), threshold_dbm=-40.0)
    assert 'out of reach' in st.reachability_refusal(far, QUICK, 1.0, QUICK.start)


def test_slot_union_limit() -> None:
    zero = st.scenario_task(QUICK)
    big = st.task_from_request(4, (0, 0), 120, 120, 8, [], -40, 0, 10, now_s=0, horizon_s=10, slot_duration_s=1,
                               active_ids=[0])
    assert big.num_points == 256 and '' != st.slot_union_refusal([zero], big, 1.0, 10)
