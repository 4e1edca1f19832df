"""End-to-end plans on the `quick` scenario (10 s, 10 slots) with the real beamformer
(isac_beamformer.slot_solver), reduced iteration caps to keep the suite short: P0 and P1 here,
P2 in test_plan_p2.py (quick_plans.py plans each once per test process)."""
import numpy as np
import pytest

from isac_beamformer import channel

from isac_planner import PenaltyOptions, PlannerOptions, plan
from isac_planner.trajectory import stack_beams
from acceptance_rules import RULES, refuse
from quick_plans import (OPTS, check_plan_meets_every_constraint, check_rate_history_and_progress,
                         planned, quick_scenario)


@pytest.mark.parametrize('scheme', ['P1'])
def test_dynamic_plan_meets_every_constraint(scn, scheme):
    check_plan_meets_every_constraint(scn, scheme)


def test_p1_plan_at_a_high_threshold_meets_every_constraint():
    """-25 dBm (15 dB above the quick scenario's): the planner finds a plan that meets the gain at
    every grid point with its own beams, not one it marks infeasible (measured: +0.47 dB, 21 s at
    load 5; -15 dBm plans too, +0.008 dB, but in 103 s: docs/BENCHMARKS.md)."""
    check_plan_meets_every_constraint(quick_scenario(-25.0), 'P1', -25.0)


@pytest.mark.parametrize('scheme', ['P0', 'P1'])
def test_rate_history_non_decreasing_and_progress_reported(scn, scheme):
    check_rate_history_and_progress(scn, scheme)


def test_p0_respects_its_constraints(scn):
    res, _ = planned('P0')
    assert res.success, res.message
    q = res.waypoints
    np.testing.assert_allclose(q[0], scn.start)
    np.testing.assert_allclose(q[-1], scn.goal)
    Ts = scn.slot_duration_s
    assert np.max(np.linalg.norm(np.diff(q, axis=0), axis=1)) <= scn.v_max * Ts * (1 + 1e-6)
    W, G = stack_beams(res.beams)
    Wq = np.concatenate([W, W[-1:]])
    Gq = np.concatenate([G, G[-1:]])
    g = channel.beam_pattern_gains(q, Wq, Gq, scn)
    assert np.all(g >= scn.gain_thresholds_w * (1 - 1e-6))
    # model-free: velocity piecewise constant on each slot, acceleration zero inside the slots
    K = res.info['steps_per_slot']
    v = res.trajectory.velocity
    for n in range(scn.num_slots):
        seg = v[n * K:(n + 1) * K]
        assert np.allclose(seg, seg[0])
    assert res.model == 'none'


def test_plan_is_deterministic_for_p1_trajectory_step(scn):
    """Same input, same output (first outer iteration of P1 with a fixed toy beamformer)."""
    from isac_beamformer import slot_solver
    fixed = [slot_solver.solve_slot(scn, np.array([500.0, 450.0]))] * scn.num_slots

    def bf(pos, warm):
        return fixed

    o = PlannerOptions(max_outer_iterations=1, sqp_maxiter=10, penalty=PenaltyOptions(max_penalty_rounds=1),
                       polish='never')
    a = plan(scn, 'P1', o, beamform=bf)
    b = plan(scn, 'P1', o, beamform=bf)
    np.testing.assert_array_equal(a.controls, b.controls)
    assert a.avg_rate == b.avg_rate


def test_same_inputs_same_plan_bit_for_bit(scn):
    """P1 planned again with the real beamformer (process pool, warm starts in the second outer
    iteration): the same controls, beams, rate and message, bit for bit."""
    a, _ = planned('P1')
    b = plan(scn, 'P1', OPTS)
    np.testing.assert_array_equal(a.controls, b.controls)
    Wa, Ga = stack_beams(a.beams)
    Wb, Gb = stack_beams(b.beams)
    np.testing.assert_array_equal(Wa, Wb)
    np.testing.assert_array_equal(Ga, Gb)
    assert a.avg_rate == b.avg_rate and a.message == b.message and a.nit == b.nit


@pytest.mark.parametrize('rule', RULES['P1'])
def test_acceptance_refuses_the_p1_plan_changed_to_break_one_rule(rule):
    """The quick P1 plan with one change per acceptance rule (acceptance_rules.py): refused for
    that rule alone, with the excess the independent DOP853 re-integration gives."""
    refuse('P1', rule)
