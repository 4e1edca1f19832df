"""Plans for users that move (issue 26 item 4): a scenario with user_tracks makes the user positions
functions of time in Algorithm 1 -- the beamforming step (P2.2) and the trajectory step (P2.7) see
slot n's users at the slot's midpoint (isac_planner.moving_users). Checked with the test's own
formulas (tests/helpers/paper_formulas.py), not the product's channel code."""
from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

from paper_formulas import paper_rates

from isac_common.scenario import load_scenario, scenario_from_dict
from isac_planner import PenaltyOptions, PlannerOptions, plan
from isac_planner.moving_users import planning_users

OPTS = PlannerOptions(max_outer_iterations=2, sqp_maxiter=30, penalty=PenaltyOptions(max_penalty_rounds=3))
# every user walks away from the service area's centre at 4 m/s: 40 m over the quick horizon
SPEED = 4.0


def _moving_scenario():
    d = load_scenario('quick').to_dict()
    users = np.asarray(d['users'], float)
    away = users - users.mean(axis=0)
    v = SPEED * away / np.linalg.norm(away, axis=1, keepdims=True)
    d['user_tracks'] = [{'velocity': [float(a), float(b)]} for a, b in v]
    return scenario_from_dict(d), v


@functools.lru_cache(maxsize=None)
def _plans():
    moving, _v = _moving_scenario()
    return plan(moving, 'P0', OPTS), plan(load_scenario('quick'), 'P0', OPTS)


def _grid_rate(scn, res, users):
    """R_ave of ``res``'s trajectory and beams with slot n's users ``users[n]`` (trapezoid over each
    slot's RK4 grid, both ends, as the plan defines it), from the test's own formulas."""
    P, K = scn.num_slots, res.info['steps_per_slot']
    w = np.full(K + 1, scn.slot_duration_s / K)
    w[[0, -1]] *= 0.5
    total = 0.0
    for n in range(P):
        scn_n = dataclasses.replace(scn, users=users[n])
        b = res.beams[n]
        for k in range(K + 1):
            pos = res.trajectory.position[n * K + k]
            total += w[k] * float(np.asarray(scn.user_weights) @ paper_rates(pos, b.w, b.gd, scn_n))
    return total / scn.horizon_s


def test_planning_users_are_the_tracks_at_the_slot_midpoints():
    moving, v = _moving_scenario()
    u = planning_users(moving)
    t = (np.arange(moving.num_slots) + 0.5) * moving.slot_duration_s
    np.testing.assert_allclose(u, moving.users[None] + t[:, None, None] * v[None], rtol=0, atol=1e-12)
    assert planning_users(load_scenario('quick')) is None
    # a window of a longer plan (receding replans): the tracks' clock, not the window's
    np.testing.assert_allclose(planning_users(moving, first_slot=3, num_slots=2), u[3:5], atol=1e-12)


def test_a_plan_for_users_that_move_rates_them_where_they_are_and_beats_the_frozen_plan():
    """The moving-world plan's R_ave is the rate (11) at each slot's moved users (recomputed); the
    frozen plan (the take-off positions) flown in the moving world rates lower; both plans are
    accepted."""
    moving, _v = _moving_scenario()
    res, frozen = _plans()
    assert res.success and frozen.success, (res.message, frozen.message)
    users = planning_users(moving)
    static = np.repeat(moving.users[None], moving.num_slots, axis=0)
    assert res.avg_rate == pytest.approx(_grid_rate(moving, res, users), rel=1e-9)
    assert frozen.avg_rate == pytest.approx(_grid_rate(moving, frozen, static), rel=1e-9)
    frozen_in_moving_world = _grid_rate(moving, frozen, users)
    assert res.avg_rate > frozen_in_moving_world * 1.05, (res.avg_rate, frozen_in_moving_world)
    # the moving-world plan's beams are not the static ones
    assert _grid_rate(moving, res, static) != pytest.approx(res.avg_rate, rel=1e-3)
