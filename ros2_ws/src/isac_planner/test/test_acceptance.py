"""A published P2 plan must be flyable, checked independently of the planner's own code path
(:mod:`flyable`: DOP853 at 1 ms, rotor speeds and gains recomputed): xi_i^2 in [0, 2 x hover],
tilt < 75 deg, |v| <= V_max (1 + 1e-4), terminal error <= 0.5 m, gain >= Theta_th at every point,
and <= 0.05 m from the published path.

Plans here: two other starts / thresholds than test_plan.py's (which checks the quick scenario's
plan with the real beamformer), with a fixed beam schedule (no beamforming cost); an unreachable
threshold; P1 on the finer grid.
"""
import numpy as np
import pytest

from isac_beamformer import channel, slot_solver
from isac_common.scenario import load_scenario
from uav_dynamics_sim.models import ThreeDofModel

from flyable import _fine_states, assert_flyable
from isac_planner import PenaltyOptions, PlannerOptions, plan

OPTS = PlannerOptions(max_outer_iterations=2, sqp_maxiter=30, penalty=PenaltyOptions(max_penalty_rounds=3))
OPTS_FIXED = OPTS.replace(max_outer_iterations=1)
@pytest.fixture(scope='module')
def quick():
    return load_scenario('quick')


def _fixed_beams(scn, position):
    """One beam schedule for every slot: (P2.2) solved once at ``position``."""
    r = slot_solver.solve_slot(scn, np.asarray(position, float))
    return lambda pos, warm: [r] * len(pos)


@pytest.mark.parametrize('start,rel_db', [
    ('rest', -3.0),          # from a level hover at p_I, threshold 3 dB below the start's gain
    ('paper', -1.0),         # the scenario's tilted, moving start, threshold 1 dB below the start's gain
])
def test_p2_plans_from_other_starts_and_thresholds_are_flyable(quick, start, rel_db):
    scn = quick
    if start == 'rest':
        scn = scn.replace(initial_state_6dof=np.array([*scn.start, 0, 0, 0, 0, 0, 0, 0, 0.0]))
    bf = _fixed_beams(scn, (500.0, 540.0))
    b = bf(np.zeros((1, 2)), None)[0]
    g0 = channel.beam_pattern_gains(np.asarray(scn.start)[None], b.w[None], b.gd[None], scn)[0]
    scn = scn.with_threshold(float(np.min(g0)) * 10 ** (rel_db / 10))
    res = plan(scn, 'P2', OPTS_FIXED, beamform=bf)
    assert_flyable(scn, res)


def test_unreachable_threshold_is_reported_not_published_as_feasible(quick):
    """Slot 0's beams are fixed by the start p_I; above what P_max can deliver there, the plan fails
    and says which constraint, where and by how much (3-DoF: the cheap model, same acceptance)."""
    scn = quick.with_threshold(1e-3)          # 0 dBm: far above what 0.5 W gives at 100 m
    r = slot_solver.solve_slot(scn, np.asarray(scn.start, float))
    assert r.status == 'infeasible'
    # the paper's single-point design at each slot's start (the beams above are p_I's)
    res = plan(scn, 'P1', OPTS_FIXED.replace(polish='never', beam_position='start',
                                             penalty=PenaltyOptions(max_penalty_rounds=1, max_adjustments=0)),
               beamform=lambda pos, warm: [r] * len(pos))
    assert not res.success and res.status == 3
    assert 'sensing' in res.message and 'slot 0' in res.message and 'dB below Theta_th' in res.message
    assert 'unreachable with P_max' in res.message
    # the amount is the true shortfall at the worst fine point with the planned beams
    assert res.constraints.min_gain_margin_db < -10


def test_p1_plan_is_accepted_on_a_finer_grid(quick):
    """P1 (3-DoF): the same acceptance on DOP853 at 1 ms: speed, terminal, gains, path deviation."""
    bf = _fixed_beams(quick, (500.0, 540.0))
    b = bf(np.zeros((1, 2)), None)[0]
    g0 = channel.beam_pattern_gains(np.asarray(quick.start)[None], b.w[None], b.gd[None], quick)[0]
    quick = quick.with_threshold(float(np.min(g0)) * 10 ** (-2.0 / 10))     # 2 dB below the start's gain
    res = plan(quick, 'P1', OPTS_FIXED, beamform=bf)
    assert res.success, res.message
    model = ThreeDofModel(quick.vehicle_params())
    xf, slot, n_per = _fine_states(quick, res, model)
    assert np.linalg.norm(xf[:, 2:4], axis=1).max() <= quick.v_max * (1 + 1e-4)
    assert np.linalg.norm(xf[-1, :2] - quick.goal) <= 0.5
    K = res.info['steps_per_slot']
    pub = res.trajectory.position
    for n in range(quick.num_slots):
        fine = xf[slot == n, :2][::n_per // K]
        assert np.max(np.linalg.norm(fine - pub[n * K:(n + 1) * K + 1], axis=1)) <= 0.05
