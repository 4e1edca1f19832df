"""A published P2 plan must be flyable, checked independently of the planner's own code path
(:mod:`flyable`: DOP853 at 1 ms, rotor speeds and gains recomputed): xi_i^2 in [0, 2 x hover],
tilt < 75 deg, |v| <= V_max (1 + 1e-4), terminal error <= 0.5 m, gain >= Theta_th at every point,
and <= 0.05 m from the published path.

Plans here: two other starts / thresholds than test_plan.py's (which checks the quick scenario's
plan with the real beamformer), with a fixed beam schedule (no beamforming cost); an unreachable
threshold (single design point, and the report of a slot path's unreachable slot); P1 on the
finer grid.
"""
import numpy as np
import pytest

from isac_beamformer import channel, slot_solver
from isac_common.scenario import load_scenario
from isac_common.units import ratio_db
from uav_dynamics_sim.models import ThreeDofModel

from flyable import _fine_states, assert_flyable, assert_gains_held
from isac_planner import PenaltyOptions, PlannerOptions, plan
from isac_planner.acceptance import _unreachable_note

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


def test_unreachable_note_names_target_time_and_amount_on_a_slot_path(quick):
    """Slot-integrated beams (the default): an 'infeasible' slot result is reported with its binding
    target, the time of its binding grid point and the best max-min ratio, all as the beamformer
    found them (the named point and target recomputed here are the worst of the path)."""
    scn = quick.with_threshold(1e-3)          # 0 dBm: unreachable with 0.5 W at 100 m
    path = np.asarray(scn.start, float) + np.linspace(0.0, 1.0, 11)[:, None] * np.array([12.0, -6.0])
    r = slot_solver.solve_slot(scn, path)
    assert r.status == 'infeasible' and r.num_points == 11
    g = channel.beam_pattern_gains(path, np.broadcast_to(r.w, (11,) + r.w.shape),
                                   np.broadcast_to(r.gd, (11,) + r.gd.shape), scn)
    ratio = g / np.asarray(scn.gain_thresholds_w)[None, :]
    assert ratio[r.binding_point, r.binding_target] == pytest.approx(ratio.min(), rel=1e-9)
    assert ratio.min() == pytest.approx(r.min_gain_ratio, rel=1e-9) and ratio.min() < 1.0
    Ts = scn.slot_duration_s
    note = _unreachable_note([r, r], [1], Ts, 'slot')              # as slot 1 of a schedule
    assert 'unreachable with P_max' in note
    assert f'slot 1 target {r.binding_target} at t = {(1 + r.binding_point / 10) * Ts:.3f} s' in note
    assert f'({ratio_db(r.min_gain_ratio, 1.0):.3g} dB)' in note
    assert 'p_I' not in note
    assert ('binds at the fixed start p_I' in _unreachable_note([r], [0], Ts, 'slot')) == (r.binding_point == 0)
    assert _unreachable_note([r], [], Ts, 'slot') == ''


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
    # the gain (12) at every 1 ms point with the planned beams, and the plan's own figure for it
    worst = assert_gains_held(quick, res, xf, slot)
    assert res.constraints.min_gain_margin_db == pytest.approx(10 * np.log10(worst), abs=1e-3)
    K = res.info['steps_per_slot']
    pub = res.trajectory.position
    for n in range(quick.num_slots):
        fine = xf[slot == n, :2][::n_per // K]
        assert np.max(np.linalg.norm(fine - pub[n * K:(n + 1) * K + 1], axis=1)) <= 0.05
