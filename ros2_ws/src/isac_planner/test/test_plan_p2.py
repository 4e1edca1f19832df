"""The P2 (6-DoF) plan on the `quick` scenario with the real beamformer: constraints on the grid,
the open-loop replay by an independent integrator, the rate history, flyability (flyable.py).
P0 and P1 are in test_plan.py; quick_plans.py plans each once per test process."""
import numpy as np
import pytest

from uav_dynamics_sim.models import SixDofModel

from flyable import assert_flyable
from quick_plans import check_plan_meets_every_constraint, check_rate_history_and_progress, planned, quick_scenario


@pytest.mark.parametrize('scheme', ['P2'])
def test_dynamic_plan_meets_every_constraint(scn, scheme):
    check_plan_meets_every_constraint(scn, scheme)


def test_p2_open_loop_replay_reproduces_waypoints(scn):
    """The planned path is the flight of its controls: (36) integrated independently of the
    planner's RK4 (scipy DOP853 at tight tolerance, slot by slot with the control held) passes
    through every planned grid point and waypoint within 1 cm."""
    from scipy.integrate import solve_ivp
    res, _ = planned('P2')
    model = SixDofModel(scn.vehicle_params())
    K = res.info['steps_per_slot']
    Ts = scn.slot_duration_s
    x = np.asarray(res.initial_state, dtype=float)
    grid, bounds = [x[:2]], [x[:2]]
    for n, u in enumerate(res.controls):
        t_eval = n * Ts + Ts * np.arange(1, K + 1) / K
        sol = solve_ivp(lambda _t, xx: model.f(xx, u), (n * Ts, (n + 1) * Ts), x, method='DOP853',
                        t_eval=t_eval, rtol=1e-11, atol=1e-9)
        assert sol.success, sol.message
        grid.extend(sol.y[:2].T)
        x = sol.y[:, -1]
        bounds.append(x[:2])
    assert np.max(np.abs(np.array(grid) - res.trajectory.position)) < 1e-2
    assert np.max(np.abs(np.array(bounds) - res.waypoints)) < 1e-2


@pytest.mark.parametrize('scheme', ['P2'])
def test_rate_history_non_decreasing_and_progress_reported(scn, scheme):
    check_rate_history_and_progress(scn, scheme)


def test_p2_plan_with_the_real_beamformer_is_flyable(scn):
    """DOP853 at 1 ms, rotor speeds and gains recomputed independently (see flyable.py)."""
    res, _ = planned('P2')
    assert_flyable(scn, res)
    c = res.constraints
    assert c.rotor_ok and c.discretisation_ok and c.max_deviation_m <= 0.05 and c.max_tilt_deg < 75


def test_p2_plan_at_a_high_threshold_is_flyable():
    """-25 dBm (15 dB above the quick scenario's): a plan that meets every constraint on the grid
    and, re-integrated at 1 ms, holds the gain with its beams, the rotor envelope and the waypoints
    (measured: +0.11 dB, 39 s at load 5; -15 dBm in 176 s: ros2_ws/src/isac_planner/README.md)."""
    scn = quick_scenario(-25.0)
    check_plan_meets_every_constraint(scn, 'P2', -25.0)
    assert_flyable(scn, planned('P2', -25.0)[0])
