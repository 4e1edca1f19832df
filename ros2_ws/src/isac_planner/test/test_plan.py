"""End-to-end plans on the `quick` scenario (10 s, 10 slots) with the real beamformer
(isac_beamformer.slot_solver), reduced iteration caps to keep the suite short."""
import numpy as np
import pytest

from isac_beamformer import channel
from isac_common.scenario import load_scenario
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel

from flyable import assert_flyable
from isac_planner import PenaltyOptions, PlannerOptions, plan
from isac_planner.trajectory import stack_beams

OPTS = PlannerOptions(max_outer_iterations=2, sqp_maxiter=30,
                      penalty=PenaltyOptions(max_penalty_rounds=3))


@pytest.fixture(scope='module')
def scn():
    return load_scenario('quick')


@pytest.fixture(scope='module')
def plans(scn):
    out = {}
    for scheme in ('P0', 'P1', 'P2'):
        progress = []
        res = plan(scn, scheme, OPTS, on_progress=progress.append)
        out[scheme] = (res, progress)
    return out


def _grid_gains(scn, res):
    """Received gains (12) on every RK4 grid point, each slot's beams held over its slot (both ends)."""
    W, G = stack_beams(res.beams)
    P, K = scn.num_slots, res.info['steps_per_slot']
    idx = (np.arange(P)[:, None] * K + np.arange(K + 1)[None, :]).ravel()
    pos = res.trajectory.position[idx]
    return channel.beam_pattern_gains(pos, np.repeat(W, K + 1, 0), np.repeat(G, K + 1, 0), scn)


@pytest.mark.parametrize('scheme', ['P1', 'P2'])
def test_dynamic_plan_meets_every_constraint(scn, plans, scheme):
    res, _ = plans[scheme]
    assert res.success, res.message
    tr = res.trajectory
    np.testing.assert_allclose(tr.position[0], scn.start, atol=1e-12)
    assert np.linalg.norm(tr.position[-1] - scn.goal) <= 0.5
    assert np.max(np.linalg.norm(tr.velocity, axis=1)) <= scn.v_max + 1e-3
    model = SixDofModel(scn.vehicle_params()) if scheme == 'P2' else ThreeDofModel(scn.vehicle_params())
    assert np.all(res.controls >= model.control_lower - 1e-9)
    assert np.all(res.controls <= model.control_upper + 1e-9)
    g = _grid_gains(scn, res)
    assert np.all(g >= scn.gain_thresholds_w[None, :] * (1 - 1e-9))
    assert res.constraints.feasible and res.constraints.min_gain_margin_db >= -1e-8
    assert res.controls.shape == (scn.num_slots, model.nu)
    assert len(res.slot_times) == scn.num_slots + 1


def test_p2_open_loop_replay_reproduces_waypoints(scn, plans):
    """The planned path is the flight of its controls: (36) integrated independently of the
    planner's RK4 (scipy DOP853 at tight tolerance, slot by slot with the control held) passes
    through every planned grid point and waypoint within 1 cm."""
    from scipy.integrate import solve_ivp
    res, _ = plans['P2']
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


@pytest.mark.parametrize('scheme', ['P0', 'P1', 'P2'])
def test_rate_history_non_decreasing_and_progress_reported(scn, plans, scheme):
    res, progress = plans[scheme]
    h = np.asarray(res.avg_rate_history)
    assert len(h) >= 1 and np.all(np.diff(h) >= -1e-12)
    assert res.avg_rate == pytest.approx(h[-1])
    phases = {p.phase for p in progress}
    assert {'beamforming', 'trajectory', 'done'} <= phases
    assert any(p.inner > 0 for p in progress)
    assert progress[-1].phase == 'done'
    # the reported R_ave is the time average of the planned rate on the grid
    W, G = stack_beams(res.beams)
    P, K = scn.num_slots, res.info['steps_per_slot']
    idx = (np.arange(P)[:, None] * K + np.arange(K + 1)[None, :]).ravel()
    r = channel.weighted_sum_rate(res.trajectory.position[idx], np.repeat(W, K + 1, 0), np.repeat(G, K + 1, 0), scn)
    w = np.full(K + 1, scn.slot_duration_s / K)
    w[[0, -1]] *= 0.5
    assert res.avg_rate == pytest.approx(float(np.tile(w, P) @ r) / scn.horizon_s, rel=1e-10)


def test_p0_respects_its_constraints(scn, plans):
    res, _ = plans['P0']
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


def test_p2_plan_with_the_real_beamformer_is_flyable(scn, plans):
    """DOP853 at 1 ms, rotor speeds and gains recomputed independently (see flyable.py)."""
    res, _ = plans['P2']
    assert_flyable(scn, res)
    c = res.constraints
    assert c.rotor_ok and c.discretisation_ok and c.max_deviation_m <= 0.05 and c.max_tilt_deg < 75


def test_same_inputs_same_plan_bit_for_bit(scn, plans):
    """P1 planned again with the real beamformer (process pool, warm starts in the second outer
    iteration): the same controls, beams, rate and message, bit for bit."""
    a, _ = plans['P1']
    b = plan(scn, 'P1', OPTS)
    np.testing.assert_array_equal(a.controls, b.controls)
    Wa, Ga = stack_beams(a.beams)
    Wb, Gb = stack_beams(b.beams)
    np.testing.assert_array_equal(Wa, Wb)
    np.testing.assert_array_equal(Ga, Gb)
    assert a.avg_rate == b.avg_rate and a.message == b.message and a.nit == b.nit
