"""Fast slot-integrated solves: the beam-space pieces of isac_beamformer.slot_solver (rate and
surrogate gradients, the user guess for the conic problem, the polish and the beam-space first step).

References are the paper's formulas (4)-(12) and (28)-(29) written in tests/helpers/paper_formulas.py
and here; conic problems are compared only as the same convex problem (its optimal value), and
a fast slot solution is checked by brute force at every grid point (power, (12), reported rate)
and against one exact SDP step (P2.5)^(k) linearised at it (no SCA end points compared, no timing).
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from isac_beamformer import slot_solver as ss
from isac_beamformer.slot_solver.feasibility import _design_sensing, _initial_point, _make_feasible, _mix_sensing
from isac_beamformer.slot_solver.geometry import _slot
from isac_beamformer.slot_solver.polish import (_ascend_beams, _guess_users, _polish, _rate_and_gradient,
                                               _surrogate_beams)
from isac_beamformer.slot_solver.prop1 import _Point
from isac_beamformer.slot_solver.step import _sca_step
from isac_common.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[4] / 'tests' / 'helpers'))
from paper_formulas import beams_gains, paper_rates, user_channel  # noqa: E402

SCN = load_scenario('paper')
K = 51


def path(p0, v, k=K):
    t = np.linspace(0.0, 1.0, k)[:, None]
    return np.asarray(p0, float) + t * np.asarray(v, float)


def trapezoid(n):
    w = np.ones(n)
    if n > 1:
        w[0] = w[-1] = 0.5
    return w / w.sum()


def quadrature(p, opts=ss.SolverOptions()):
    """The objective points of the slot average (uniformly spread over the path) and weights."""
    qi = np.unique(np.round(np.linspace(0, len(p) - 1, opts.objective_points)).astype(int))
    t = qi.astype(float)
    w = np.zeros(len(qi))
    w[:-1] += 0.5 * np.diff(t)
    w[1:] += 0.5 * np.diff(t)
    return p[qi], w / w.sum()


def slot_objective(p, w, gd, scn):
    """sum_q omega_q sum_m rho_m R_m(p_q), (11) averaged over the objective points."""
    pts, wq = quadrature(p)
    return float(sum(a * np.dot(scn.user_weights, paper_rates(x, w, gd, scn)) for x, a in zip(pts, wq)))


def test_rate_and_surrogate_gradients_against_formulas_and_finite_differences() -> None:
    scn = SCN
    p = path((480.0, 470.0), (10.0, 5.0))
    sl = _slot(scn, p)
    rng = np.random.default_rng(3)
    M, N = scn.num_users, scn.num_antennas
    V = (rng.normal(size=(M, N)) + 1j * rng.normal(size=(M, N))) / np.sqrt(2 * M * N)
    Gs = rng.normal(size=(N, N)) + 1j * rng.normal(size=(N, N))
    Gs = 0.1 * Gs @ Gs.conj().T / np.trace(Gs @ Gs.conj().T).real
    q = np.einsum('vn,nl,vl->v', sl.h.conj(), Gs, sl.h).real
    P = scn.p_max_w
    # the rate value is (11) on the objective points (W: beams sqrt(P) V, G_d = P Gs)
    R, g = _rate_and_gradient(sl, V, q)
    assert R == pytest.approx(slot_objective(p, V * np.sqrt(P), Gs * P, scn), rel=1e-10)
    # the surrogate value is (28) at E^(k) up to its constant: differences are exact
    E = 1.0 + rng.uniform(10.0, 1e3, size=len(sl.h))
    S1, gs = _rate_and_gradient(sl, V, q, E)
    for fun, grad, extra in ((lambda X: _rate_and_gradient(sl, X, q)[0], g, None),
                             (lambda X: _rate_and_gradient(sl, X, q, E)[0], gs, E)):
        for _ in range(3):
            D = rng.normal(size=(M, N)) + 1j * rng.normal(size=(M, N))
            eps = 1e-7
            fd = (fun(V + eps * D) - fun(V - eps * D)) / (2 * eps)
            assert fd == pytest.approx(float(np.real(np.vdot(grad, D))), rel=1e-5, abs=1e-8)
    # (28) from its definition, log2(tot) - [log2 E + (interf - E) / (E ln 2)], differences only
    V2 = V * 1.3
    own = lambda X: np.abs(np.einsum('vn,vn->v', sl.h.conj(), X[sl.mv])) ** 2  # noqa: E731
    tot = lambda X: np.sum(np.abs(sl.h.conj() @ X.T) ** 2, axis=1) + q + 1.0  # noqa: E731
    sur = lambda X: float(sl.rhov @ (np.log2(tot(X)) - (tot(X) - own(X)) / (E * np.log(2))))  # noqa: E731
    assert _rate_and_gradient(sl, V2, q, E)[0] - S1 == pytest.approx(sur(V2) - sur(V), rel=1e-9)


@pytest.mark.parametrize('start', ['cold', 'solved'])
def test_guessed_user_blocks_give_the_same_conic_step(start) -> None:
    """The user guess only sizes the conic problem: the step's optimum equals the all-user SDP's."""
    scn = SCN
    p = path((450.0, 525.0), (12.0, -9.0))
    sl = _slot(scn, p)
    N = scn.num_antennas
    if start == 'cold':
        pt = _Point(np.zeros((scn.num_users, N), complex), np.eye(N, dtype=complex) / N)
    else:                                                 # beams of a neighbouring slot
        r = ss.solve_slot(scn, path((440.0, 535.0), (12.0, -9.0)))
        pt = _Point(r.w / np.sqrt(scn.p_max_w), r.gd / scn.p_max_w)
    guess = _guess_users(sl, pt, ss.SolverOptions())
    assert 0 < len(guess) < scn.num_users
    opts = ss.SolverOptions(backend='direct')
    _, _, _, a = _sca_step(sl, pt, 0, guess, opts)
    sl_all = _slot(scn, p)
    _, _, _, b = _sca_step(sl_all, pt, 0, list(range(scn.num_users)), ss.SolverOptions(backend='direct',
                                                                                        drop_users=False))
    assert a.solver_value == pytest.approx(b.solver_value, rel=2e-6)


@pytest.mark.parametrize('th, p0, v', [(1e-7, (500.0, 420.0), (15.0, 0.0)), (1e-5, (500.0, 420.0), (15.0, 0.0)),
                                        (1e-5, (525.351, 476.505), (14.733, -2.818))],
                         ids=['slack', '1e-05', 'binding'])
def test_fast_slot_solution_brute_force_and_one_exact_step(th, p0, v) -> None:
    """Cold fast solve: feasible at every grid point, reported numbers recomputed, and no exact SCA
    step (P2.5)^(k) from the returned beams raises the slot objective by more than the stop test.
    'binding': a bench slot where (12) binds at the solution (polished with (12) imposed)."""
    scn = SCN.with_threshold(th)
    p = path(p0, v)
    opts = ss.SolverOptions()
    res = ss.solve_slot(scn, p, options=opts)
    assert res.status == 'optimal', res.message
    P = scn.p_max_w
    S = np.einsum('mi,mj->ij', res.w, res.w.conj()) + res.gd
    assert np.trace(S).real <= P * (1 + 1e-6)
    assert np.linalg.eigvalsh(0.5 * (res.gd + res.gd.conj().T))[0] >= -1e-9 * P
    ratio = np.array([beams_gains(x, res.w, res.gd, scn) for x in p]) / scn.gain_thresholds_w[None, :]
    assert ratio.min() >= 1.0 - 1e-6
    assert res.min_gain_ratio == pytest.approx(ratio.min(), rel=1e-9)
    rates = np.array([np.dot(scn.user_weights, paper_rates(x, res.w, res.gd, scn)) for x in p])
    assert res.weighted_sum_rate == pytest.approx(float(trapezoid(K) @ rates), rel=1e-9)
    R = slot_objective(p, res.w, res.gd, scn)
    assert res.history[-1] == pytest.approx(R, rel=1e-9)
    assert np.all(np.diff(res.history) >= -1e-9 * abs(R))
    assert res.prop1_min_eig_gd >= -opts.psd_tol
    # one exact step from the returned beams: its rank-one beams do not beat them by more than
    # the stop test, i.e. the returned point is an SCA fixed point to that tolerance
    step = ss.solve_sca_step(scn, p, res.w, res.gd, ss.SolverOptions(backend='direct'))
    assert slot_objective(p, step.w, step.gd, scn) <= R * (1 + 2 * opts.rel_tol)
    # and the surrogate (28) touches the objective at the linearisation point: the step's conic
    # optimum is at least R (up to the solver's precision)
    assert step.solver_value >= R * (1 - 1e-6)


def test_polish_keeps_every_grid_point_feasible_or_declines() -> None:
    """Polished beams meet (12) at every grid point and the budget, with a higher slot rate (or the
    polish declines)."""
    p = path((450.0, 525.0), (0.0, -15.0))
    N, M = SCN.num_antennas, SCN.num_users
    seen = 0
    for th in (1e-7, 1e-5):
        scn = SCN.with_threshold(th)
        sl = _slot(scn, p)
        # start: half the budget on maximum-ratio beams at the slot's middle, half isotropic
        V = np.array([user_channel(p[K // 2], m, scn) for m in range(M)])
        V = V / np.linalg.norm(V) * np.sqrt(0.5)
        pt = _Point(V, np.eye(N, dtype=complex) * 0.5 / N)
        ratio0 = np.array([beams_gains(x, V * np.sqrt(scn.p_max_w), pt.G * scn.p_max_w, scn) for x in p])
        assert (ratio0 / scn.gain_thresholds_w[None, :]).min() >= 1.0
        R0 = slot_objective(p, V * np.sqrt(scn.p_max_w), pt.G * scn.p_max_w, scn)
        out = _polish(sl, pt, R0, ss.SolverOptions(polish_min_ratio=0.0))
        if out is None:
            continue
        seen += 1
        q, Rq = out
        w, gd = q.V * np.sqrt(scn.p_max_w), q.G * scn.p_max_w
        assert Rq == pytest.approx(slot_objective(p, w, gd, scn), rel=1e-9)
        assert Rq > R0
        S = np.einsum('mi,mj->ij', w, w.conj()) + gd
        assert np.trace(S).real <= scn.p_max_w * (1 + 1e-6)
        assert np.linalg.eigvalsh(0.5 * (gd + gd.conj().T))[0] >= -1e-9 * scn.p_max_w
        ratio = np.array([beams_gains(x, w, gd, scn) for x in p]) / scn.gain_thresholds_w[None, :]
        assert ratio.min() >= 1.0 - 1e-6
    assert seen >= 1, 'no polish accepted: this test proves nothing'


@pytest.mark.parametrize('p0, v', [((501.182, 519.799), (14.567, -3.579)), ((525.351, 476.505), (14.733, -2.818))],
                         ids=['mixed-start', 'first-step-start'])
def test_polish_with_sensing_meets_every_grid_point(p0, v) -> None:
    """Where the unconstrained ascent would break (12), the polish ascends with (12) imposed (SLSQP,
    :func:`_ascend_beams_sensing`): from the cold beam-space first step (mixed with S* just to (12)
    where it misses it: sensing binds at the start), it raises the slot rate and meets the budget and
    (12) at every grid point (brute force, in watts), where the polish without it declines.  Two
    bench slots at -20 dBm whose solutions bind."""
    from dataclasses import replace
    scn = SCN.with_threshold(1e-5)
    p = path(p0, v)
    opts = ss.SolverOptions()
    sl = _slot(scn, p)
    t_s, S_s = _design_sensing(sl, opts)
    P, N = scn.p_max_w, scn.num_antennas
    zero = np.zeros((N, N), complex)
    V1 = _surrogate_beams(sl, _initial_point(sl, S_s, t_s), opts)
    V, G, ok = _make_feasible(sl, V1, zero, opts)
    if not ok:
        V, G, ok = _mix_sensing(sl, V1, opts)
    assert ok
    R0 = slot_objective(p, V * np.sqrt(P), G * P, scn)
    Va = _ascend_beams(sl, V, zero, 1.0, opts.polish_maxiter)
    ratio_a = np.array([beams_gains(x, Va * np.sqrt(P), zero, scn) for x in p]) / scn.gain_thresholds_w[None, :]
    assert ratio_a.min() < 1.0, 'the unconstrained ascent keeps (12) here: this test proves nothing'
    assert _polish(sl, _Point(V, G), R0, replace(opts, polish_sensing=False)) is None
    out = _polish(sl, _Point(V, G), R0, opts)
    assert out is not None
    q, Rq = out
    w, gd = q.V * np.sqrt(P), q.G * P
    assert Rq == pytest.approx(slot_objective(p, w, gd, scn), rel=1e-9)
    assert Rq > R0
    S = np.einsum('mi,mj->ij', w, w.conj()) + gd
    assert np.trace(S).real <= P * (1 + 1e-6)
    assert np.linalg.eigvalsh(0.5 * (gd + gd.conj().T))[0] >= -1e-9 * P
    ratio = np.array([beams_gains(x, w, gd, scn) for x in p]) / scn.gain_thresholds_w[None, :]
    assert ratio.min() >= 1.0 - 1e-6


def test_ws_seed_option_is_checked() -> None:
    with pytest.raises(ValueError):
        _slot(SCN, path((450.0, 525.0), (1.0, 0.0)), ws_seed='middle')
    far = _slot(SCN, path((450.0, 525.0), (0.0, -15.0)), ws_seed='far')
    ends = _slot(SCN, path((450.0, 525.0), (0.0, -15.0)), ws_seed='ends')
    assert set(far.ws) <= set(ends.ws) and len(far.ws) == SCN.num_targets


@pytest.mark.parametrize('target', [1.0, 1.05])
def test_sensing_mix_of_a_first_step_that_misses_the_thresholds(target) -> None:
    """Where the beam-space first step (G_d = 0) misses (12), mixing in S* meets the budget and
    (12) at every grid point with ratio ``target`` to the design level (brute force, in watts) with
    the least such share: the worst grid gain then sits on that level."""
    scn = SCN.with_threshold(1e-5)
    p = path((464.416, 519.608), (-2.366, -14.812))
    opts = ss.SolverOptions()
    sl = _slot(scn, p)
    t_s, S_s = _design_sensing(sl, opts)
    level = min(1.0 + opts.path_gain_margin, t_s) * target
    N = scn.num_antennas
    V1 = _surrogate_beams(sl, _initial_point(sl, S_s, t_s), opts)
    P = scn.p_max_w
    zero = np.zeros((N, N), complex)
    ratio1 = np.array([beams_gains(x, V1 * np.sqrt(P), zero, scn) for x in p]) / scn.gain_thresholds_w[None, :]
    assert ratio1.min() < level, 'the first step meets (12) here: this test proves nothing'
    V, G, ok = _mix_sensing(sl, V1, opts, target=target)
    assert ok
    w, gd = V * np.sqrt(P), G * P
    S = np.einsum('mi,mj->ij', w, w.conj()) + gd
    assert np.trace(S).real <= P * (1 + 1e-9)
    assert np.linalg.eigvalsh(0.5 * (gd + gd.conj().T))[0] >= -1e-12 * P
    ratio = np.array([beams_gains(x, w, gd, scn) for x in p]) / scn.gain_thresholds_w[None, :]
    assert ratio.min() >= level * (1 - 1e-9)
    assert ratio.min() <= level * (1 + 1e-5)
    # the beams keep their directions (scaled by one factor), G_d is a multiple of S*
    f = np.linalg.norm(V) / np.linalg.norm(V1)
    np.testing.assert_allclose(V, f * V1, atol=1e-12)
    theta = np.trace(G).real
    np.testing.assert_allclose(G, theta * S_s, atol=1e-12)
    assert f ** 2 + theta == pytest.approx(1.0, rel=1e-9)
