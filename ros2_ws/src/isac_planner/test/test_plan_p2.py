"""The P2 (6-DoF) plan on the `quick` scenario with the real beamformer: constraints on the grid,
the rate history, flyability and the open-loop replay by an independent integrator (flyable.py).
P0 and P1 are in test_plan.py; quick_plans.py plans each once per test process."""
import pytest

from acceptance_rules import RULES, refuse
from flyable import assert_flyable
from quick_plans import check_plan_meets_every_constraint, check_rate_history_and_progress, planned, quick_scenario


@pytest.mark.parametrize('scheme', ['P2'])
def test_dynamic_plan_meets_every_constraint(scn, scheme):
    check_plan_meets_every_constraint(scn, scheme)


@pytest.mark.parametrize('scheme', ['P2'])
def test_rate_history_non_decreasing_and_progress_reported(scn, scheme):
    check_rate_history_and_progress(scn, scheme)


def test_p2_plan_with_the_real_beamformer_is_flyable(scn):
    """DOP853 at 1 ms, rotor speeds and gains recomputed independently (see flyable.py); the
    planned path is the flight of its controls: the independent integration passes within 1 cm of
    every planned grid point and waypoint."""
    res, _ = planned('P2')
    assert_flyable(scn, res, path_tol_m=1e-2)
    c = res.constraints
    assert c.rotor_ok and c.discretisation_ok and c.max_deviation_m <= 0.05 and c.max_tilt_deg < 75


def test_p2_plan_at_a_high_threshold_is_flyable():
    """-25 dBm (15 dB above the quick scenario's): a plan that meets every constraint on the grid
    and, re-integrated at 1 ms, holds the gain with its beams, the rotor envelope and the waypoints
    (measured: +0.11 dB, 39 s at load 5; -15 dBm in 176 s: docs/BENCHMARKS.md)."""
    scn = quick_scenario(-25.0)
    check_plan_meets_every_constraint(scn, 'P2', -25.0)
    assert_flyable(scn, planned('P2', -25.0)[0])


@pytest.mark.parametrize('rule', RULES['P2'])
def test_acceptance_refuses_the_p2_plan_changed_to_break_one_rule(rule):
    """The quick P2 plan with one change per acceptance rule (acceptance_rules.py, the rotor
    envelope included): refused for that rule alone, with the excess the independent DOP853
    re-integration gives."""
    refuse('P2', rule)
