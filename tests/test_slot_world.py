"""The slot's world (issue 26): SlotWorld validation, the slot problem of the present users only
mapped back to all M users (absent users: zero beam, zero rate), per-slot solves, the request's
per-slot fields, and the truth between samples. Rates and gains recomputed with the test's own
formulas (paper_formulas), not the product's channel module."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from paper_formulas import beams_gains, paper_rates  # noqa: E402

from isac_beamformer import slot_solver, world_solve
from isac_beamformer.conversions import point, slot_worlds_from_request, slot_worlds_to_request
from isac_common import validation
from isac_common.errors import InputError
from isac_common.scenario import load_scenario
from isac_common.slot_world import SlotWorld, is_scenario_world, scenario_world, slot_scenario, truth_at

SCN = load_scenario('quick')
UAV = np.array([500.0, 500.0])


def world(users=None, weights=None, targets=None, thresholds=None) -> SlotWorld:
    return SlotWorld(users=SCN.users if users is None else users,
                     user_weights=SCN.user_weights if weights is None else weights,
                     targets=SCN.targets if targets is None else targets,
                     gain_thresholds_w=SCN.gain_thresholds_w if thresholds is None else thresholds)


@pytest.mark.parametrize('kw, match', [
    (dict(users=np.zeros((8, 3))), 'users'),
    (dict(users=np.full((8, 2), np.nan)), 'not finite'),
    (dict(weights=np.ones(7)), 'user_weights'),
    (dict(weights=-np.ones(8)), '>= 0'),
    (dict(weights=np.zeros(8)), 'no user present'),
    (dict(thresholds=-SCN.gain_thresholds_w), 'thresholds'),
    (dict(targets=np.zeros((3, 2))), 'gain_thresholds_w'),
])
def test_slot_world_refuses_bad_values(kw, match):
    with pytest.raises(InputError, match=match):
        world(**kw)


def test_scenario_world_is_the_papers_problem_unchanged():
    w0 = scenario_world(SCN)
    assert is_scenario_world(SCN, w0)
    sub, idx = slot_scenario(SCN, w0)
    assert list(idx) == list(range(SCN.num_users))
    a = world_solve.solve_world_slot(SCN, w0, UAV)
    b = slot_solver.solve_slot(SCN, UAV)
    assert np.array_equal(a.w, b.w) and np.array_equal(a.gd, b.gd) and a.weighted_sum_rate == b.weighted_sum_rate


def test_absent_users_get_no_beam_and_zero_rate_and_the_others_are_served_where_they_are():
    rng = np.random.default_rng(3)
    moved = SCN.users + rng.uniform(-40, 40, size=SCN.users.shape)
    weights = SCN.user_weights.copy()
    weights[[1, 5]] = 0.0                      # users 1 and 5 left the service in this slot
    targets, th = SCN.targets[::3], SCN.gain_thresholds_w[::3]   # a slot with fewer sensing points
    wd = world(moved, weights, targets, th)
    res = world_solve.solve_world_slot(SCN, wd, UAV)
    assert res.status == 'optimal', res.message
    assert res.w.shape == (SCN.num_users, SCN.num_antennas) and res.user_rates.shape == (SCN.num_users,)
    assert np.all(res.w[[1, 5]] == 0) and np.all(res.user_rates[[1, 5]] == 0)
    assert set(res.active_users) <= {0, 2, 3, 4, 6, 7}
    # every user's rate (11) recomputed from the returned beams at the world's positions
    here = dataclasses.replace(SCN, users=moved, targets=targets, gain_thresholds_w=th)
    rates = paper_rates(UAV, res.w, res.gd, here)
    np.testing.assert_allclose(res.user_rates, rates, rtol=1e-9, atol=1e-12)
    assert res.weighted_sum_rate == pytest.approx(float(rates @ weights), rel=1e-9)
    assert np.sum(rates > 1e-3) >= 2
    gains = beams_gains(UAV, res.w, res.gd, here)
    assert np.min(gains / th) >= 1 - 1e-6
    np.testing.assert_allclose(res.target_gains_w, gains, rtol=1e-9)
    power = np.sum(np.abs(res.w) ** 2) + np.trace(res.gd).real
    assert power <= SCN.p_max_w * (1 + 1e-6)
    # beams for the take-off positions serve the moved users worse than beams for where they are
    stale = slot_solver.solve_slot(SCN, UAV)
    w_stale = stale.w.copy()
    w_stale[[1, 5]] = 0.0
    assert float(paper_rates(UAV, w_stale, stale.gd, here) @ weights) < res.weighted_sum_rate


def test_schedule_solves_runs_of_equal_worlds_and_the_static_runs_as_before():
    positions = np.array([[480.0, 500.0], [500.0, 500.0], [520.0, 500.0]])
    moved = world(SCN.users + 25.0)
    worlds = [scenario_world(SCN), scenario_world(SCN), moved]
    got = world_solve.solve_world_schedule(SCN, positions, worlds, workers=1)
    ref = slot_solver.solve_schedule(SCN, positions[:2], workers=1)
    for a, b in zip(got[:2], ref):
        assert np.array_equal(a.w, b.w) and a.weighted_sum_rate == b.weighted_sum_rate
    here = dataclasses.replace(SCN, users=moved.users)
    np.testing.assert_allclose(got[2].user_rates, paper_rates(positions[2], got[2].w, got[2].gd, here),
                               rtol=1e-9, atol=1e-12)


def _request(n_slots: int, **fields):
    from isac_msgs.srv import SolveBeamforming
    req = SolveBeamforming.Request(positions=[point(500.0 + k, 500.0, 100.0) for k in range(n_slots)])
    for k, v in fields.items():
        setattr(req, k, v)
    return req


def test_request_fields_round_trip_and_bad_ones_are_refused_with_the_field():
    M = SCN.num_users
    w1 = world(SCN.users + 5.0, np.r_[0.0, np.ones(M - 1)], SCN.targets[:2], SCN.gain_thresholds_w[:2])
    w2 = world(SCN.users - 5.0, np.ones(M), SCN.targets[2:7], SCN.gain_thresholds_w[2:7])
    req = slot_worlds_to_request(_request(2), [w1, w2])
    validation.solve_request(req, SCN.num_antennas, M)
    back = slot_worlds_from_request(req, SCN)
    assert back[0].same_as(w1) and back[1].same_as(w2)
    assert slot_worlds_from_request(_request(2), SCN) is None          # empty: today's request
    only_users = _request(1, slot_users=[point(x + 1, y) for x, y in SCN.users])
    (w,) = slot_worlds_from_request(only_users, SCN)
    assert np.array_equal(w.targets, SCN.targets) and np.array_equal(w.user_weights, SCN.user_weights)
    pts = [point(x, y) for x, y in SCN.users]
    bad = [
        (dict(slot_users=pts[:-1]), 'slot_users'),
        (dict(slot_user_weights=[1.0] * (M - 1) + [-1.0]), 'slot_user_weights'),
        (dict(slot_user_weights=[0.0] * M), 'no user present'),
        (dict(slot_user_weights=[float('nan')] + [1.0] * (M - 1)), 'slot_user_weights'),
        (dict(slot_users=[point(float('inf'), 0.0)] + pts[1:]), 'slot_users'),
        (dict(slot_target_counts=[2], slot_targets=[point(1, 2)], slot_target_thresholds_w=[1e-9]), 'slot_targets'),
        (dict(slot_target_counts=[1], slot_targets=[point(1, 2)], slot_target_thresholds_w=[]), 'thresholds'),
        (dict(slot_target_counts=[1], slot_targets=[point(1, 2)], slot_target_thresholds_w=[-1.0]), '>= 0'),
        (dict(slot_target_counts=[1], slot_targets=[point(1, 2)], slot_target_thresholds_w=[float('nan')]), 'finite'),
        (dict(slot_targets=[point(1, 2)], slot_target_thresholds_w=[1e-9]), 'without slot_target_counts'),
        (dict(slot_target_counts=[1, 1], slot_targets=[point(1, 2)] * 2, slot_target_thresholds_w=[1e-9] * 2),
         'slot_target_counts'),
    ]
    for fields, match in bad:
        with pytest.raises(InputError, match=match):
            validation.solve_request(_request(1, **fields), SCN.num_antennas, M)


def test_truth_between_samples_moves_each_user_on_with_its_velocity():
    stamps = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 2.0]])      # user 1 omitted from the 2nd sample
    present = np.array([[True, True], [True, True], [False, True]])
    pos = np.array([[[0, 0], [10, 0]], [[1, 0], [10, 0]], [[9, 9], [10, 4]]], float)
    vel = np.array([[[1, 0], [0, 2]], [[1, 0], [0, 2]], [[0, 0], [0, 2]]], float)
    xy, pr = truth_at(np.array([-0.5, 0.5, 1.5, 2.5]), stamps, present, pos, vel)
    np.testing.assert_allclose(xy[:, 0], [[-0.5, 0], [0.5, 0], [1.5, 0], [9, 9]])
    np.testing.assert_allclose(xy[:, 1], [[10, -1], [10, 1], [10, 3], [10, 5]])
    assert pr[:, 0].tolist() == [True, True, True, False] and pr[:, 1].all()


def test_rates_at_moving_users_match_the_formula():
    from isac_beamformer import channel
    rng = np.random.default_rng(5)
    K, M, N = 4, SCN.num_users, SCN.num_antennas
    pos = rng.uniform(400, 600, size=(K, 2))
    users = SCN.users[None] + rng.uniform(-30, 30, size=(K, M, 2))
    W = (rng.normal(size=(K, M, N)) + 1j * rng.normal(size=(K, M, N))) * 0.05
    G = np.stack([np.eye(N) * 1e-3] * K).astype(complex)
    present = rng.uniform(size=(K, M)) > 0.3
    got = channel.user_rates_at(pos, W, G, SCN, users, present)
    for k in range(K):
        ref = paper_rates(pos[k], W[k], G[k], dataclasses.replace(SCN, users=users[k])) * present[k]
        np.testing.assert_allclose(got[k], ref, rtol=1e-9, atol=1e-12)


def test_a_slot_without_sensing_points_is_solved_and_reports_no_gains():
    wd = world(targets=np.zeros((0, 2)), thresholds=np.zeros(0))
    res = world_solve.solve_world_slot(SCN, wd, UAV)
    assert res.status == 'optimal', res.message
    assert res.target_gains_w.shape == (0,) and res.gain_thresholds_w.shape == (0,)
    np.testing.assert_allclose(res.user_rates, paper_rates(UAV, res.w, res.gd, SCN), rtol=1e-9, atol=1e-12)
    assert np.sum(np.abs(res.w) ** 2) + np.trace(res.gd).real <= SCN.p_max_w * (1 + 1e-6)


def test_moving_users_slots_are_chained_like_solve_schedule_chains_them():
    """Three slots whose users move every slot: each slot after the first is the solve warm-started
    from the previous slot's beams (same chunk, as solve_schedule chains a static schedule); the
    rates are (11) at each slot's own users."""
    positions = np.array([[480.0, 500.0], [482.0, 500.0], [484.0, 500.0]])
    worlds = [world(SCN.users + 3.0 * k) for k in range(3)]
    got = world_solve.solve_world_schedule(SCN, positions, worlds, workers=1)
    for k, res in enumerate(got):
        here = dataclasses.replace(SCN, users=worlds[k].users)
        np.testing.assert_allclose(res.user_rates, paper_rates(positions[k], res.w, res.gd, here),
                                   rtol=1e-9, atol=1e-12)
    sub1, _ = slot_scenario(SCN, worlds[1])
    chained = slot_solver.solve_slot(sub1, positions[1], warm_start=(got[0].w, got[0].gd))
    assert np.array_equal(chained.w, got[1].w)
