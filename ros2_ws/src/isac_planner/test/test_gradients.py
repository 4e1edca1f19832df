"""Exact gradient of the penalised objective (43) vs central finite differences (P1 and P2).

The beams are a fixed, simple but physical schedule (random communication beams plus an isotropic
sensing covariance, power-normalised to P_max); the gain thresholds are set to the 60 % quantile
of the gains along the rolled-out trajectory so that the sensing part of Gamma (44) is active, the
speed bound is lowered so that the speed part is active, the rotor envelope (6-DoF) is narrowed to
the 30-70 % quantiles of xi_i^2 so that both of its sides are active (with ``tilt``, the planning
envelope's tilt limit too, as a bound on the mean xi_i^2 at its median), and varsigma = 0.05 keeps
the relaxation varsigma^epsilon O below the violations.
"""
import dataclasses

import numpy as np
import pytest

from isac_common.scenario import load_scenario
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel

from isac_planner.options import PenaltyOptions, PlanningEnvelope
from isac_planner.trajectory import TrajectoryProblem


def _beams(scn, rng):
    P, M, N = scn.num_slots, scn.num_users, scn.num_antennas
    W = rng.standard_normal((P, M, N)) + 1j * rng.standard_normal((P, M, N))
    G = np.tile(np.eye(N, dtype=complex), (P, 1, 1))
    for p in range(P):
        s = np.sum(np.abs(W[p]) ** 2) + np.trace(G[p]).real
        W[p] *= np.sqrt(0.7 * scn.p_max_w / s)
        G[p] *= 0.7 * scn.p_max_w / s
    return [(W[p], G[p]) for p in range(P)]


def _problem(scheme, seed, tilt=False):
    rng = np.random.default_rng(seed)
    scn = load_scenario('quick')
    beams = _beams(scn, rng)
    if scheme == 'P1':
        model, x0 = ThreeDofModel(scn.vehicle_params()), scn.initial_state_3dof
        u = np.column_stack([rng.uniform(0.2, 0.6, scn.num_slots), rng.uniform(-np.pi, np.pi, scn.num_slots)])
    else:
        model, x0 = SixDofModel(scn.vehicle_params()), scn.initial_state_6dof
        u = rng.normal(0.0, 300.0, (scn.num_slots, 3))
    K = 20    # fewer RK4 steps than the plant (0.05 s) keeps the test fast; the maths is the same
    pen = PenaltyOptions(terminal_scale_m=30.0)
    prob = TrajectoryProblem(scn, model, x0, beams, K, pen)
    ev = prob.evaluate(u)
    th = np.quantile(ev.gains, 0.6)
    vmax = 0.8 * np.max(np.linalg.norm(ev.x[:, 2:4], axis=1))
    scn2 = scn.with_threshold(th).replace(v_max=float(vmax))
    if scheme == 'P2':
        # rotor envelope active on both sides: bounds at the 30 % / 70 % quantiles of xi_i^2
        vp = model.params
        s = ev.rotor_sq
        model = SixDofModel(dataclasses.replace(
            vp, max_thrust_to_weight=max(1.01, float(np.quantile(s, 0.7) / vp.hover_rotor_speed_squared)),
            min_rotor_speed_squared=max(0.0, float(np.quantile(s, 0.3)))))
    env = None
    if tilt:
        env = PlanningEnvelope(rotor_fraction=1.0, max_tilt_rad=1.0, rotor_hi=model.params.max_rotor_speed_squared,
                               mean_rotor_hi=float(np.median(np.mean(s, axis=1))), chi_hi=model.params.chi_max)
    return TrajectoryProblem(scn2, model, x0, beams, K, pen, rotor_margin=1e-3, envelope=env), u


@pytest.mark.parametrize('scheme,seed,tilt', [('P1', 3, False), ('P1', 4, False), ('P2', 5, False),
                                               ('P2', 6, False), ('P2', 7, True)])
def test_penalised_gradient_matches_central_fd(scheme, seed, tilt):
    prob, u = _problem(scheme, seed, tilt)
    vs, mu = 0.05, 100.0
    f, gu, gvs, t = prob.penalized(u, vs, mu)
    # every penalty term active (the rotor envelope too, for the 6-DoF model)
    assert t['Gamma_gain'] > 0 and t['Gamma_speed'] > 0 and t['Omega'] > 0
    if scheme == 'P2':
        assert t['Gamma_rotor'] > 0
        s = prob.evaluate(u).rotor_sq
        assert np.any(s > prob.s_hi) and np.any(s < prob.s_lo)
        if tilt:       # the planning tilt limit is active on part of the grid
            m = np.mean(s, axis=1)
            assert prob.mean_hi is not None and np.any(m > prob.mean_hi) and np.any(m < prob.mean_hi)
    w = vs ** -prob.penalty.kappa
    assert w * t['Gamma'] > 1e-3 * abs(t['Q'])
    rng = np.random.default_rng(seed + 100)
    entries = [(i, j) for i in range(u.shape[0]) for j in range(u.shape[1])]
    picks = [entries[k] for k in rng.choice(len(entries), size=8, replace=False)]
    scale = np.abs(gu).max()
    for (i, j) in picks:
        h = 1e-6 if scheme == 'P1' else 1e-3
        up, um = u.copy(), u.copy()
        up[i, j] += h
        um[i, j] -= h
        fd = (prob.penalized(up, vs, mu)[0] - prob.penalized(um, vs, mu)[0]) / (2 * h)
        err = abs(gu[i, j] - fd) / max(abs(fd), 1e-3 * scale)
        assert err < 1e-5, (i, j, gu[i, j], fd, err)
    h = 1e-7
    fd = (prob.penalized(u, vs + h, mu)[0] - prob.penalized(u, vs - h, mu)[0]) / (2 * h)
    assert abs(gvs - fd) / abs(fd) < 1e-5


def test_window_rejoin_terms_gradient_matches_central_fd():
    """The receding window's terminal terms in Omega (45): velocity and, for the 6-DoF model, the
    attitude and body rates at the window's end (isac_planner.receding.WindowProblem) -- exact
    gradient vs central differences, and the attitude part really counted."""
    from isac_planner.receding import WindowProblem
    prob, u = _problem('P2', 5)
    ev = prob.evaluate(u)
    rng = np.random.default_rng(11)
    args = (prob.scn, prob.model, prob.x0, prob.beams, prob.K, prob.penalty)
    x_end = ev.x[-1]
    v_t = x_end[2:4] + rng.normal(0.0, 2.0, 2)
    a_t = x_end[4:10] + rng.normal(0.0, 0.2, 6)
    win = WindowProblem(*args, rotor_margin=1e-3, v_target=v_t, attitude_target=a_t)
    base = WindowProblem(*args, rotor_margin=1e-3, v_target=v_t)
    vs, mu = 0.05, 100.0
    f, gu, _, t = win.penalized(u, vs, mu)
    t0 = base.penalized(u, vs, mu)[3]
    assert t['Omega'] > t0['Omega'] * 1.5          # the attitude part is in Omega
    picks = [(i, j) for i, j in zip(rng.integers(0, u.shape[0], 8), rng.integers(0, u.shape[1], 8))]
    scale = np.abs(gu).max()
    for (i, j) in picks:
        h = 1e-3
        up, um = u.copy(), u.copy()
        up[i, j] += h
        um[i, j] -= h
        fd = (win.penalized(up, vs, mu)[0] - win.penalized(um, vs, mu)[0]) / (2 * h)
        assert abs(gu[i, j] - fd) / max(abs(fd), 1e-3 * scale) < 1e-5, (i, j, gu[i, j], fd)


@pytest.mark.parametrize('scheme,seed', [('P1', 3), ('P2', 5)])
def test_value_only_evaluation_is_the_full_evaluations_value(scheme, seed):
    """SLSQP's line search gets Q_mu from penalized_value (no sensitivities, no channel gradients):
    it must be the same number as penalized's, bit for bit, or the SQP path would change."""
    prob, u = _problem(scheme, seed)
    vs, mu = 0.05, 100.0
    u2 = u + 1e-3                                   # not in the cache: computed by the value-only path
    f_val = prob.penalized_value(u2, vs, mu)
    ev_val = prob.evaluate_values(u2)
    assert ev_val.dgains is None and ev_val.dwsr is None
    prob._cache.clear()
    f, _, _, t = prob.penalized(u2, vs, mu)
    ev = prob.evaluate(u2)
    assert t['Gamma_gain'] > 0 and t['Gamma_speed'] > 0
    assert f_val == f
    assert np.array_equal(ev_val.x, ev.x) and np.array_equal(ev_val.gains, ev.gains)
    assert np.array_equal(ev_val.wsr, ev.wsr) and ev_val.avg_rate == ev.avg_rate
    if scheme == 'P2':
        assert t['Gamma_rotor'] > 0 and np.array_equal(ev_val.rotor_sq, ev.rotor_sq)


@pytest.mark.parametrize('scheme', ['P1', 'P2'])
def test_rate_objective_gradient_matches_fd(scheme):
    prob, u = _problem(scheme, 11)
    f, g = prob.objective(u)
    assert np.isclose(f, -prob.evaluate(u).avg_rate)
    d = np.random.default_rng(2).standard_normal(u.shape)
    h = 1e-6 if scheme == 'P1' else 1e-2
    fd = (prob.objective(u + h * d)[0] - prob.objective(u - h * d)[0]) / (2 * h)
    assert abs(np.sum(g * d) - fd) / abs(fd) < 1e-5


def test_forward_sensitivities_match_adjoint():
    from isac_planner._sens import adjoint_gradient, forward_sensitivities
    prob, u = _problem('P2', 7)
    ev = prob.evaluate(u)
    S = forward_sensitivities(ev.ro.A_k, ev.ro.B_k, ev.ro.slot_of_step, prob.P, 4)
    gx = np.zeros_like(ev.x)
    gx[-1, 0] = 1.0
    gx[123, 3] = 2.0
    ga = adjoint_gradient(ev.ro.A_k, ev.ro.B_k, ev.ro.slot_of_step, gx, prob.P).ravel()
    gf = S[-1, 0] + 2.0 * S[123, 3]
    np.testing.assert_allclose(ga, gf, rtol=1e-10, atol=1e-12 * np.abs(gf).max())


def test_a_diverged_rollout_never_passes_the_feasibility_check():
    """SLSQP trial points can leave the flight envelope (pitch beyond pi/2: tan blows up and the
    states become NaN). Every comparison with NaN is False, so such a plan once passed as
    feasible and the planner asked the beamformer for NaN positions (a failed sweep cell)."""
    from isac_planner.algorithm1 import Iterate, better
    from isac_planner.options import PlannerOptions
    from isac_planner.exact_penalty import ControlScaler, check_plan
    prob, u = _problem('P2', 5)
    opts = PlannerOptions()
    scaler = ControlScaler(prob.model, opts, prob.P)
    ok = check_plan(prob, u, opts, scaler)
    assert np.isfinite(ok.max_violation)
    x0 = prob.x0.copy()
    x0[5] = np.pi / 2          # pitch at the singularity of tan(eta): the rollout is not finite
    bad = TrajectoryProblem(prob.scn, prob.model, x0, list(zip(prob.W, prob.Gd)), prob.K, prob.penalty)
    assert not np.all(np.isfinite(bad.evaluate(u, sensitivities=False).x))
    chk = check_plan(bad, u, opts, scaler)
    assert not chk.ok and 'diverged' in chk.message and chk.max_violation == np.inf
    # the one NaN guard of Algorithm 1: a non-finite iterate is infeasible and never the best
    it = Iterate.make((True, float('nan'), 0.0), None, [], None)
    assert not it.feasible and not better(it, Iterate.make((False, 1.0, 1.0), None, [], None))
