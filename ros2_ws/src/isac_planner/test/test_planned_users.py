"""The planner reacts to the users' reports (issue 26 item 4, isac_planner.replan_session "Users"):
receding windows plan for the users predicted from their reports, static reports leave the
windows bit-identical, and a user leaving requests exactly one remainder re-plan adopted at a
boundary not yet entered.  The plan in force is test_rescue's cheap quick P1 plan (initial
trajectory, maximum-ratio beams); rates are recomputed with the test's own formulas
(tests/helpers/paper_formulas.py) at positions the test predicts with the filter itself."""
from __future__ import annotations

import dataclasses
import os
import sys
import threading
import time

import numpy as np
import pytest

# the repository's independent formulas (tests/helpers), as tests/conftest.py puts them on the path
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), '..', '..', '..', '..', 'tests',
                                'helpers'))
from paper_formulas import paper_rates  # noqa: E402

from isac_common.simtime import SIM_TIME_OFFSET_S  # noqa: E402
from isac_common.user_prediction import UserPredictor  # noqa: E402
from isac_planner import PlannerOptions  # noqa: E402
from isac_planner import receding as rc  # noqa: E402
from isac_planner.algorithm1 import steps_per_slot  # noqa: E402
from isac_planner.replan_session import ReplanSession, ReplanSettings  # noqa: E402
from uav_dynamics_sim.disturbances import Disturbances  # noqa: E402

pytest.importorskip('nav_msgs.msg')
pytest.importorskip('isac_msgs.msg')

from test_rescue import Flight, _plan  # noqa: E402

PERIOD, LATENCY = 0.5, 0.3           # the world node's defaults: 2 Hz, measured 0.3 s before receipt
COV = 1e-4 * np.eye(2)


@pytest.fixture(scope='module')
def p1():
    return _plan('P1')


def _walk(scn, v):
    """Users at the scenario's positions at t = 0 walking at constant velocities ``v`` (M, 2)."""
    return lambda t: np.asarray(scn.users, float) + t * np.asarray(v, float)


def _feed(session, positions, until, absent=lambda m, t: False, cov=COV):
    """The world node's reports (receipt k * PERIOD, measured LATENCY earlier) up to plan time
    ``until``, held by the session as its node would hold them."""
    k = 1
    while k * PERIOD <= until + 1e-9:
        t_rx, t_meas = k * PERIOD, k * PERIOD - LATENCY
        pos = positions(t_meas)
        reps = [(m, not absent(m, t_meas), t_meas + SIM_TIME_OFFSET_S, pos[m], cov) for m in range(len(pos))]
        session.hold_reports(t_rx + SIM_TIME_OFFSET_S, reps)
        k += 1


def _session(scn, rec, settings=ReplanSettings()):
    s = ReplanSession(scn, settings, lambda: PlannerOptions(), users=UserPredictor(scn.num_users))
    s.begin(rec)
    return s


def _window(scn, model, rec, first, hw, users=None, weights=None):
    s = _session(scn, rec)
    x_pred = s.nominal[first]
    return rc.window_problem(scn, model, s.nominal, x_pred, first, hw, rec.beams[first:], PlannerOptions(),
                             slot_users=users, slot_user_weights=weights)[0], s


def _grid_rate(prob, controls, users, weights):
    """R_ave of the window problem's trajectory with slot n's users ``users[n]`` weighted
    ``weights[n]`` (trapezoid over each slot's RK4 grid), from the test's own formulas."""
    x = prob.evaluate(controls, sensitivities=False).x
    K, dt = prob.K, prob.Ts / prob.K
    w = np.full(K + 1, dt)
    w[[0, -1]] *= 0.5
    total = 0.0
    for n in range(prob.P):
        scn_n = dataclasses.replace(prob.scn, users=users[n])
        b = prob.beams[n]
        for k in range(K + 1):
            total += w[k] * float(weights[n] @ paper_rates(x[n * K + k, :2], b.w, b.gd, scn_n))
    return total / prob.T


def test_a_window_for_predicted_users_rates_them_where_the_filter_puts_them(p1):
    """Users walking away at 6 m/s, reported 2 Hz: the window of slots 4-7 planned at t = 3.9 s rates
    each slot's users at the filter's prediction for the slot's midpoint (its own UserPredictor fed
    the same reports, not the session's), user 2 reported gone has weight 0; that R_ave differs
    from the scenario's users' R_ave on the same controls."""
    scn, model, rec = p1
    away = np.asarray(scn.users) - np.mean(scn.users, axis=0)
    walk = _walk(scn, 6.0 * away / np.linalg.norm(away, axis=1, keepdims=True))
    gone = lambda m, t: m == 2 and t > 2.0  # noqa: E731
    first, hw, t_now = 4, 4, 3.9
    prob0, s = _window(scn, model, rec, first, hw)
    _feed(s, walk, t_now, gone)
    assert s.apply_reports(t_now).tolist() == [2]          # user 2's presence changed
    users, weights = s.window_users(first, hw)
    prob, _ = _window(scn, model, rec, first, hw, users, weights)
    # the test's own filter over the same reports (receipt <= t_now)
    ref = UserPredictor(scn.num_users)
    for k in range(1, int(t_now / PERIOD) + 1):
        tm = k * PERIOD - LATENCY
        for m, xy in enumerate(walk(tm)):
            ref.update(m, not gone(m, tm), tm, xy, COV)
    mids = (first + np.arange(hw) + 0.5) * scn.slot_duration_s
    ref_users = np.stack([ref.positions_at(t, scn.users)[0] for t in mids])
    ref_w = np.tile(np.where(np.arange(scn.num_users) == 2, 0.0, 1.0), (hw, 1))
    # the prediction is the walk (noise-free reports, constant velocity) to within centimetres
    live = np.arange(scn.num_users) != 2
    np.testing.assert_allclose(ref_users[:, live], np.stack([walk(t) for t in mids])[:, live], atol=0.05)
    u = rec.controls[first:first + hw]
    r = prob.evaluate(u, sensitivities=False).avg_rate
    assert r == pytest.approx(_grid_rate(prob, u, ref_users, ref_w), rel=1e-9)
    static = np.repeat(np.asarray(scn.users, float)[None], hw, axis=0)
    r0 = prob0.evaluate(u, sensitivities=False).avg_rate
    assert r0 == pytest.approx(_grid_rate(prob0, u, static, np.ones((hw, scn.num_users))), rel=1e-9)
    assert abs(r - r0) > 1e-3 * r0, (r, r0)


def test_static_reports_leave_the_window_bit_identical(p1):
    """Reports that put every user where the scenario has it, present, (and none at all) give the
    scenario's window: window_users says None, and a replan is bit-identical to one without
    reports; the scenario's users passed explicitly per slot give the same bits too."""
    scn, model, rec = p1
    first, hw = 3, 3
    opts = rc.window_options(PlannerOptions(), 5)
    s = _session(scn, rec)
    assert s.window_users(first, hw) == (None, None)        # nothing received yet
    _feed(s, _walk(scn, np.zeros((scn.num_users, 2))), 2.9, cov=np.zeros((2, 2)))
    assert s.apply_reports(2.9).size == 0 and s.reports.predictor.has_reports
    assert s.window_users(first, hw) == (None, None)
    x_pred = s.nominal[first]
    base = rc.replan_window(scn, model, s.plan_in_force, s.nominal, x_pred, first, hw, opts)
    tiled = np.repeat(np.asarray(scn.users, float)[None], hw, axis=0)
    explicit = rc.replan_window(scn, model, s.plan_in_force, s.nominal, x_pred, first, hw, opts, slot_users=tiled,
                                slot_user_weights=np.ones((hw, scn.num_users)))
    assert base.success and np.array_equal(base.controls, explicit.controls)
    assert base.avg_rate == explicit.avg_rate


def test_a_user_leaving_requests_one_remainder_replan_adopted_at_a_boundary_not_yet_entered(p1):
    """Standing users, user 5 reported gone from t = 3.2 s (received at 3.5 s) to the end: the
    session sees the change at the first boundary entered after the receipt (tau_4), requests one
    remainder re-plan, plans slots 5-9 for the users without user 5 and the plant adopts it exactly
    at tau_5; later reports (user 5 still gone) request nothing more.  No routine window
    (min_window_slots 10).  The flight waits for the loop to deal with each boundary (zero latency
    in plan time)."""
    scn, _, rec = p1
    Ts = scn.slot_duration_s
    f = Flight(scn, rec, Disturbances())
    session = _session(scn, rec, ReplanSettings(min_window_slots=10, sqp_maxiter=15))
    standing = _walk(scn, np.zeros((scn.num_users, 2)))
    _feed(session, standing, scn.horizon_s, lambda m, t: m == 5 and t >= 3.2)
    reports, published = [], []

    def publish(r):
        published.append(r)
        f.publish(r)
    stop = threading.Event()
    th = threading.Thread(target=session.loop, args=(stop, publish, reports.append, print), daemon=True)
    th.start()
    try:
        for _ in range(int(round(f.horizon / f.sim.period))):
            session.observe_control(f.sim.last_applied, f.rotor_sq())
            session.observe(f.odometry(), f.t)
            deadline = time.monotonic() + 120.0
            while ((session.handled_slot < min(session.odom_slot, scn.num_slots - 1)
                    or session.remainder_pending is not None) and time.monotonic() < deadline):
                time.sleep(0.005)
            assert session.remainder_pending is None, 'the remainder re-plan did not finish'
            f.step()
    finally:
        stop.set()
        session.wake()
        th.join(10.0)
    rem = [(r.outcome, r.trigger_slot, r.first_slot) for r in reports if r.kind == 'remainder']
    assert rem == [('requested', 4, 5), ('adopted', 4, 5)], [r.text for r in reports]
    assert 'user(s) 5 left' in session.remainder_events[0]['reason']
    assert session.remainder_counts == dict(requested=1, adopted=1, late=0, failed=0, infeasible=0)
    assert [r.kind for r in reports] == ['remainder', 'remainder']       # no window, no rescue
    rev = published[0]
    assert rev.first_slot == 5 and len(rev.controls) == scn.num_slots - 5
    assert f.adoptions.adopted[1] == (rev.revision, pytest.approx(5 * Ts))
    # planned without user 5: the remainder's window problem as the session built it
    users, weights = session.window_users(5, scn.num_slots - 5)
    assert users is None and weights is not None and np.all(weights[:, 5] == 0) and np.all(weights[:, :5] == 1)
    assert np.hypot(*(f.sim.x[:2] - scn.goal)) < 1.0
    # as the node publishes them (PlannerStatus phase remainder) and metrics.json counts them
    from isac_analysis import metrics as mt
    from isac_analysis.metrics.sections import _replan
    from isac_planner.conversions import replan_status_msg
    from uav_dynamics_sim.conversions import stamp
    data = mt.MissionData()
    for r in reports:
        msg = replan_status_msg('P1', r.revision, r.first_slot, r.latency_s, r.outcome, r.counts, r.message,
                                stamp(0.0), r.kind, r.trigger_slot)
        assert msg.phase == 'remainder' and msg.outer_iteration == 4
        data.planner_status.append({'phase': msg.phase, 'outer_iteration': int(msg.outer_iteration),
                                    'message': msg.message, 'replan_outcome': msg.replan_outcome,
                                    'replan_first_slot': int(msg.replan_first_slot),
                                    'replan_latency_s': float(msg.replan_latency_s)})
    assert (msg.replans_adopted, msg.replans_late, msg.replans_failed) == (1, 0, 0)
    m = {}
    _replan(data, m)
    assert m['replan']['enabled'] is False and m['rescue']['triggered'] == 0
    assert {k: m['remainder'][k] for k in ('requested', 'adopted', 'late', 'failed', 'infeasible')} == dict(
        requested=1, adopted=1, late=0, failed=0, infeasible=0)
    assert 'user(s) 5 left' in m['remainder']['reasons'][0]
