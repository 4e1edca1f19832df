"""Receding-horizon window replans (isac_planner.receding) on the `quick` scenario, P1 (3-DoF).

Cheap on purpose: the plan in force is the initial trajectory (isac_planner.initial) with fixed
beams (maximum-ratio beams to the users plus an isotropic radar covariance, half of P_max each,
at each slot's start) and a sensing threshold set so that the gain constraint (38c) is active near
the targets -- no beamformer solve.  The window plans are checked by an independent re-integration
(scipy DOP853 of the 3-DoF model (13) written out here) and isac_beamformer.channel's gains (12).
"""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from isac_beamformer import channel
from isac_common.scenario import load_scenario
from uav_dynamics_sim.integrate import rollout

from isac_planner import PlannerOptions
from isac_planner import receding as rc
from isac_planner.algorithm1 import steps_per_slot
from isac_planner.initial import initial_controls
from isac_planner.planner import make_model

OPTS = rc.window_options(PlannerOptions(), sqp_maxiter=15)


@pytest.fixture(scope='module')
def setup():
    base = load_scenario('quick')
    model, x0 = make_model(base, 'P1')
    K = steps_per_slot(base)
    u0, _ = initial_controls(base, model, x0, K, PlannerOptions())
    x = rollout(model, x0, u0, base.slot_duration_s, K).x
    beams = channel.maximum_ratio_schedule(x[::K][:-1, :2], base)
    # threshold: 1 dB below the weakest gain of the initial trajectory (active constraint nearby)
    from isac_planner.trajectory import TrajectoryProblem
    g = TrajectoryProblem(base, model, x0, beams, K).evaluate(u0, sensitivities=False).gains
    scn = base.with_threshold(float(g.min()) * 10 ** -0.1)
    plan = rc.PlanInForce('P1', 0, 0, x0, u0, beams)
    nominal = plan.boundary_states(model, scn.slot_duration_s, K)
    return scn, model, K, plan, nominal


def _f13(scn, u, a_ext=(0.0, 0.0)):
    """3-DoF model (13) written out: x'' = g tan(chi) cos(delta) - K_d |vx| vx / m + a_x, likewise y
    (a_ext: a constant external acceleration, the wind)."""
    vp = scn.vehicle_params()
    chi, delta = u

    def f(_t, s):
        vx, vy = s[2], s[3]
        return [vx, vy, vp.g * np.tan(chi) * np.cos(delta) - vp.k_d * abs(vx) * vx / vp.mass + a_ext[0],
                vp.g * np.tan(chi) * np.sin(delta) - vp.k_d * abs(vy) * vy / vp.mass + a_ext[1]]
    return f


def _dop853_grid(scn, x0, controls, K, a_ext=(0.0, 0.0)):
    """Positions of (13) (DOP853, rtol 1e-10) at the K + 1 grid times of every slot, the slot's
    control held: (len(controls) K + 1, 2)."""
    Ts = scn.slot_duration_s
    x, out = np.asarray(x0, float), [np.asarray(x0, float)[:2]]
    for u in controls:
        sol = solve_ivp(_f13(scn, u, a_ext), (0.0, Ts), x, method='DOP853', t_eval=np.linspace(0.0, Ts, K + 1),
                        rtol=1e-10, atol=1e-9)
        assert sol.success
        out.extend(sol.y.T[1:, :2])
        x = sol.y[:, -1]
    return np.array(out)


def _independent_check(scn, x_pred, controls, beams, target, a_ext=(0.0, 0.0)):
    """Re-integrate with DOP853 every 1 ms; every constraint at every point; returns |p(end) - target|."""
    Ts = scn.slot_duration_s
    t_eval = np.linspace(0.0, Ts, int(round(Ts / 1e-3)) + 1)
    x = np.asarray(x_pred, float)
    th = np.asarray(scn.gain_thresholds_w, float)
    vp = scn.vehicle_params()
    for n, u in enumerate(controls):
        assert 0.0 - 1e-12 <= u[0] <= vp.chi_max + 1e-12
        sol = solve_ivp(_f13(scn, u, a_ext), (0.0, Ts), x, method='DOP853', t_eval=t_eval, rtol=1e-10, atol=1e-9)
        assert sol.success
        xs = sol.y.T
        assert np.max(np.hypot(xs[:, 2], xs[:, 3])) <= scn.v_max * (1 + 1e-4)
        b = beams[n]
        W = np.broadcast_to(b.w, (len(xs),) + b.w.shape)
        G = np.broadcast_to(b.gd, (len(xs),) + b.gd.shape)
        gains = channel.beam_pattern_gains(xs[:, :2], W, G, scn)
        assert np.all(gains >= th[None, :] * (1 - 1e-6)), (n, float((gains / th).min()))
        x = xs[-1]
    return float(np.linalg.norm(x[:2] - np.asarray(target, float))), x


def test_window_plan_meets_constraints_and_terminal_rejoin(setup):
    scn, model, K, plan, nominal = setup
    f, H = 2, 4
    x_pred = nominal[f].copy()
    x_pred[:4] += [3.0, -2.0, 1.0, -0.5]           # pushed off the plan
    res = rc.replan_window(scn, model, plan, nominal, x_pred, f, H, OPTS)
    assert res.success, res.message
    assert res.terminal == 'rejoin' and res.window_slots == H
    assert res.controls.shape == (H, 2) and res.nit >= 1 and res.latency_s > 0
    err, x_end = _independent_check(scn, x_pred, res.controls, plan.beams[f:f + H], nominal[f + H, :2])
    assert err <= OPTS.terminal_tol_m
    # the velocity part of the rejoin condition (a penalty term, not a hard bound): much closer
    # to the nominal velocity than the 1.1 m/s push
    assert np.linalg.norm(x_end[2:4] - nominal[f + H, 2:4]) < 0.5
    # the new plan in force: the window, then the old plan's tail; from the predicted state
    new = res.plan
    assert (new.revision, new.first_slot) == (1, f)
    np.testing.assert_array_equal(new.x0, x_pred)
    np.testing.assert_array_equal(new.controls[:H], res.controls)
    np.testing.assert_array_equal(new.controls[H:], plan.controls[f + H:])
    assert new.beams == plan.beams[f:]


def test_a_revision_whose_remainder_cannot_be_flown_is_refused(setup):
    """A revision is the window plus the plan in force's tail from the window's end state; the tail
    is open loop, so the whole remainder must be flyable (V_max, envelope, ending near p_F), not
    only the window.  Refused: no new plan in force, status 3, the reason named."""
    scn, model, K, plan, nominal = setup
    f, H = 2, 4
    # the nominal remainder from the nominal state is flyable ...
    assert rc.remainder_violation(scn, model, nominal, nominal[f], f, plan.beams[f:], plan.controls[f:], OPTS) == ''
    # ... from a state above V_max it is not
    x_fast = nominal[f].copy()
    x_fast[2:4] = 1.2 * scn.v_max * np.array([0.6, 0.8])
    why = rc.remainder_violation(scn, model, nominal, x_fast, f, plan.beams[f:], plan.controls[f:], OPTS)
    assert 'V_max' in why
    # the replan itself applies it: a window that rejoins 3 m beside the point the old tail starts
    # from passes its own acceptance test, but its revision would end ~3 m from p_F
    x_pred = nominal[f].copy()
    x_pred[:4] += [3.0, -2.0, 1.0, -0.5]
    beside = nominal.copy()
    beside[f + H, :2] += [3.0, 0.0]
    res = rc.replan_window(scn, model, plan, beside, x_pred, f, H, OPTS)
    assert not res.success and res.status == 3 and res.plan is None
    assert 'feasible; revision refused' in res.message and 'from p_F' in res.message, res.message


def test_window_reaching_the_end_keeps_the_terminal_condition(setup):
    scn, model, K, plan, nominal = setup
    f = 6
    x_pred = nominal[f].copy()
    x_pred[:4] += [-2.0, 2.5, -0.8, 0.6]
    res = rc.replan_window(scn, model, plan, nominal, x_pred, f, 10, OPTS)
    assert res.success, res.message
    assert res.terminal == 'goal' and res.window_slots == scn.num_slots - f
    err, _ = _independent_check(scn, x_pred, res.controls, plan.beams[f:], scn.goal)
    assert err <= OPTS.terminal_tol_m


def test_warm_start_is_the_plan_in_force_shifted(setup):
    scn, model, K, plan, nominal = setup
    # a revision in force from slot 3; replan for slot 5 -> the warm start is its controls from slot 5
    x3 = nominal[3].copy()
    x3[:2] += [1.0, 1.0]
    r1 = rc.replan_window(scn, model, plan, nominal, x3, 3, 10, OPTS)
    assert r1.success, r1.message
    rev = r1.plan
    x5 = rollout(model, rev.x0, rev.controls, scn.slot_duration_s, K).x[2 * K].copy()
    r2 = rc.replan_window(scn, model, rev, nominal, x5, 5, 3, OPTS)
    np.testing.assert_array_equal(r2.start_controls, rev.controls[2:5])
    assert r2.success and r2.plan.revision == 2 and r2.plan.beams == rev.beams[2:]
    err, _ = _independent_check(scn, x5, r2.controls, rev.beams[2:5], nominal[8, :2])
    assert err <= OPTS.terminal_tol_m
    # cold start: the initial trajectory of the window (not the plan in force)
    r3 = rc.replan_window(scn, model, rev, nominal, x5, 5, 3, OPTS, warm=False)
    assert not np.array_equal(r3.start_controls, rev.controls[2:5])
    with pytest.raises(ValueError):
        rc.replan_window(scn, model, rev, nominal, x5, 2, 3, OPTS)     # before the revision's first slot


def test_predict_state_matches_an_independent_integration(setup):
    scn, model, K, plan, nominal = setup
    x = nominal[4].copy()
    u = plan.controls[4]
    got = rc.predict_state(model, x, u, 0.737, 0.01)
    sol = solve_ivp(_f13(scn, u), (0.0, 0.737), x, method='DOP853', rtol=1e-11, atol=1e-10)
    np.testing.assert_allclose(got, sol.y[:, -1], atol=1e-6)


def test_predict_tracking_keeps_the_present_tracking_error(setup):
    scn, model, K, plan, nominal = setup
    Ts = scn.slot_duration_s
    # on the plan at a boundary: the prediction is the plan's next boundary state
    np.testing.assert_allclose(rc.predict_tracking(model, plan, nominal[3], 3 * Ts, 4 * Ts, Ts, K), nominal[4],
                               atol=1e-9)
    # off the plan by e mid-slot: the plan's next boundary state + e (the plan's state at t_meas from
    # the test's own RK4 rollout of the plan)
    x = rollout(model, plan.x0, plan.controls, Ts, K).x
    k = 3 * K + K // 2
    e = np.array([1.5, -0.7, 0.3, 0.2])
    got = rc.predict_tracking(model, plan, x[k] + e, k * Ts / K, 4 * Ts, Ts, K)
    np.testing.assert_allclose(got, nominal[4] + e, atol=1e-9)



WIND_N = np.array([14.0, -10.0])          # the graph test's wind force on the 3 kg vehicle


def test_boundary_prediction_with_the_observers_estimate_is_closer_to_the_plant(scn):
    """The plant (saturated 6-DoF (36) at 1 kHz) flies a held torque command under a constant wind
    force; the disturbance observer takes its states over the first slot; the 'model' prediction of
    the state at the next boundary (one slot later) from the state at the end of the first slot,
    with the estimate, lands within 2 cm of where the plant is then, and at least 20x closer than
    without it (the wind-free model drifts by about a t^2 / 2, a = wind / mass: 2.4 m)."""
    from uav_dynamics_sim.disturbance_observer import DisturbanceObserver
    from uav_dynamics_sim.disturbances import Disturbances
    from uav_dynamics_sim.models import SixDofModel
    from uav_dynamics_sim.plant import PlantSimulator
    vp, Ts, K = scn.vehicle_params(), scn.slot_duration_s, steps_per_slot(scn)
    x0 = np.array([450.0, 525.0, 8.0, -5.0, 0.1, -0.15, 0.3, 0.0, 0.0, 0.0])
    u = np.array([20.0, -15.0, 0.0])
    sim = PlantSimulator(x0, vp, None, Disturbances(wind_force_n=tuple(WIND_N)))
    obs = DisturbanceObserver(vp)
    obs.update(sim.t, sim.x, u)
    while sim.t < Ts - 1e-9:
        sim.step(u_override=u)
        obs.update(sim.t, sim.x, u)
    t_meas, x_meas = sim.t, sim.x.copy()
    while sim.t < 2 * Ts - 1e-9:
        sim.step(u_override=u)
    truth = sim.x
    model = SixDofModel(vp)
    plan = rc.PlanInForce('P2', 0, 0, x0, np.tile(u, (scn.num_slots, 1)), [None] * scn.num_slots)
    dt = float(vp.integration_step_s)
    a_est = obs.estimate().accel_mps2
    with_est = rc.predict_boundary(model, plan, x_meas, t_meas, 2 * Ts, Ts, K, 'model', dt, a_est)
    without = rc.predict_boundary(model, plan, x_meas, t_meas, 2 * Ts, Ts, K, 'model', dt, None)
    e_with = np.linalg.norm(with_est[:2] - truth[:2])
    e_without = np.linalg.norm(without[:2] - truth[:2])
    assert e_without > 0.7 * 0.5 * np.linalg.norm(WIND_N) / vp.mass * Ts ** 2   # a t^2/2, less the drag's share
    assert e_with < 0.02 and e_with < e_without / 20, (e_with, e_without)
    np.testing.assert_allclose(with_est[2:4], truth[2:4], atol=0.02)
    # 'tracking' integrates no dynamics: the estimate does not enter
    np.testing.assert_array_equal(rc.predict_boundary(model, plan, x_meas, t_meas, 2 * Ts, Ts, K, 'tracking', dt, a_est),
                                  rc.predict_tracking(model, plan, x_meas, t_meas, 2 * Ts, Ts, K))


def test_compensated_controls_fly_the_same_path_under_the_wind(setup):
    scn, model, K, plan, nominal = setup
    a = WIND_N / scn.vehicle_params().mass
    u0 = plan.controls * [0.5, 1.0]                         # attack angles below chi_max: nothing clipped
    u = rc.compensate_controls(model, u0, None, a)
    assert np.all(u[:, 0] < model.control_upper[0])
    x_nom = rollout(model, plan.x0, u0, scn.slot_duration_s, K).x
    x_w = rollout(model.with_external_accel(a), plan.x0, u, scn.slot_duration_s, K).x
    np.testing.assert_allclose(x_w, x_nom, atol=1e-8)
    # and back: from the wind's controls to the calm's
    np.testing.assert_allclose(rc.compensate_controls(model, u, a, None), u0, atol=1e-12)
    np.testing.assert_array_equal(rc.compensate_controls(model, u0, a, a), u0)
    # clipped at chi_max where the wind asks for more than the vehicle has
    hi = rc.compensate_controls(model, np.tile([model.control_upper[0], np.pi], (1, 1)), None, a)
    assert hi[0, 0] == model.control_upper[0]


def test_window_plan_under_an_estimated_wind(setup):
    """A window planned with the wind in its model meets every constraint when the wind blows
    (independent DOP853 with the force), rejoins; its revision's waypoint acceleration is the
    vehicle's own (p'' - a_ext, what the plant's tracker inverts)."""
    scn, model, K, plan, nominal = setup
    a = WIND_N / scn.vehicle_params().mass
    f, H = 2, 4
    x_pred = nominal[f].copy()
    x_pred[:4] += [1.0, -0.8, 0.5, -0.3]
    res = rc.replan_window(scn, model, plan, nominal, x_pred, f, H, OPTS, external_accel=a)
    assert res.success, res.message
    np.testing.assert_array_equal(res.start_controls, rc.compensate_controls(model, plan.controls[f:f + H], None, a))
    err, _ = _independent_check(scn, x_pred, res.controls, plan.beams[f:f + H], nominal[f + H, :2], a)
    assert err <= OPTS.terminal_tol_m
    new = res.plan
    np.testing.assert_array_equal(new.external_accel, a)
    np.testing.assert_allclose(new.controls[H:], rc.compensate_controls(model, plan.controls[f + H:], None, a))
    rec = rc.revision_result(new, model, scn)
    tr = rec.trajectory
    u_pt = np.vstack([new.controls[np.repeat(np.arange(len(new.controls)), K)], new.controls[-1:]])
    # the vehicle's own acceleration: (13) written out here, without the wind, at the revision's states
    own = np.array([_f13(scn, u)(0.0, x)[2:4] for x, u in zip(tr.state, u_pt)])
    np.testing.assert_allclose(tr.acceleration, own, rtol=0, atol=1e-9)
    # the path itself is the one flown in the wind: DOP853 of (13) with the force, on the grid
    np.testing.assert_allclose(tr.position, _dop853_grid(scn, x_pred, new.controls, K, a), rtol=0, atol=1e-5)


@pytest.fixture(scope='module')
def hover6(setup):
    """A 6-DoF plan in force on the quick scenario: level hover (an equilibrium of (36) with zero
    torques), with the 3-DoF fixture's beams (only the gains of a window depend on them)."""
    scn, _, K, plan3, _ = setup
    model, _ = make_model(scn, 'P2')
    x0 = np.array([450.0, 525.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    plan = rc.PlanInForce('P2', 0, 0, x0, np.zeros((scn.num_slots, 3)), plan3.beams)
    return scn, model, K, plan, plan.boundary_states(model, scn.slot_duration_s, K)


def test_predict_tracking_6dof_keeps_the_plans_attitude(hover6):
    """6-DoF: the translational tracking error is carried, the attitude and rates are the plan's
    (the measured ones answer forces the wind-free model does not have)."""
    scn, model, K, plan, nominal = hover6
    Ts = scn.slot_duration_s
    e = np.array([1.5, -0.7, 0.3, 0.2, 0.3, -0.25, 0.1, 0.8, -0.6, 0.2])
    got = rc.predict_tracking(model, plan, nominal[3] + e, 3 * Ts, 4 * Ts, Ts, K)
    np.testing.assert_allclose(got[:4], nominal[4, :4] + e[:4], atol=1e-9)
    np.testing.assert_allclose(got[4:], nominal[4, 4:], atol=1e-12)


def test_tail_tracker_flies_back_onto_the_nominal_plan(hover6):
    """From a state 0.3 m, 1 deg and 3 deg/s off the nominal, the nominal torques open loop drift
    metres away by the end; the tracker's tail (independent re-integration 10x finer) ends on the
    nominal end state, within the box (41), piecewise constant per slot."""
    scn, model, K, plan, nominal = hover6
    Ts, P, f = scn.slot_duration_s, scn.num_slots, 2
    tt = rc.tail_tracker(model, plan, Ts, K)
    x = nominal[f] + np.array([0.3, -0.2, 0.1, 0.0, np.radians(1.0), -np.radians(0.5), 0.0,
                               np.radians(3.0), 0.0, 0.0])
    u = tt.controls(model, x, f, Ts, K)
    assert u.shape == (P - f, 3)
    assert np.all(np.abs(u) <= model.control_upper)
    end = rollout(model, x, u, Ts, 10 * K).x[-1]
    open_loop = rollout(model, x, plan.controls[f:], Ts, 10 * K).x[-1]
    assert np.linalg.norm(open_loop[:2] - nominal[P, :2]) > 5.0                     # the drift it removes
    assert np.linalg.norm(end[:2] - nominal[P, :2]) < 0.05
    assert np.linalg.norm(end[2:4] - nominal[P, 2:4]) < 0.05
    assert np.max(np.abs(end[4:] - nominal[P, 4:])) < np.radians(0.5)
    # on the nominal itself the tail is the nominal controls
    np.testing.assert_allclose(tt.controls(model, nominal[f], f, Ts, K), plan.controls[f:], atol=1e-9)


def test_window_attitude_term_and_its_gradient(hover6):
    """The window's running attitude term: zero along the nominal attitude path, positive off it,
    and its exact gradient (through the RK4 adjoint) matches central differences of Q."""
    scn, model, K, plan, nominal = hover6
    f, H = 2, 3
    tt = rc.tail_tracker(model, plan, scn.slot_duration_s, K)
    path = tt.path(model, f, H, scn.slot_duration_s, K)
    prob, kind = rc.window_problem(scn, model, nominal, nominal[f], f, H, plan.beams[f:], OPTS,
                                   attitude_path=path, attitude_weight=10.0)
    assert prob._attitude_cost(prob.evaluate(plan.controls[f:f + H]).x)[0] == pytest.approx(0.0, abs=1e-20)
    u = plan.controls[f:f + H] + np.array([300.0, -200.0, 100.0])
    c = prob._attitude_cost(prob.evaluate(u).x)[0]
    assert c > 0
    val, g = prob.objective(u)
    from isac_planner.trajectory import TrajectoryProblem
    base, _ = TrajectoryProblem.objective(prob, u)
    assert val == pytest.approx(base + c, rel=1e-12)
    d = np.random.default_rng(1).normal(size=u.shape)
    h = 1.0
    fd = (prob.objective(u + h * d)[0] - prob.objective(u - h * d)[0]) / (2 * h)
    assert float(np.sum(g * d)) == pytest.approx(fd, rel=1e-5)
