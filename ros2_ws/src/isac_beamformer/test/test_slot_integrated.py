"""Slot-integrated beamforming: beams held over a slot path, (12) at every grid point, slot-average
rate objective (the integral of (P2.2) on the grid), working set, Proposition 1 on a slot.

Every number is recomputed here from the paper's formulas ((4)-(7) channels, (10)-(12) rates and
gains, (28)-(29) surrogate), independently of isac_beamformer.channel.  No test compares the end
points of two SCA runs or depends on timing.
"""
import numpy as np
import pytest

from isac_beamformer import slot_solver as ss
from isac_beamformer.slot_solver.geometry import _slot
from isac_beamformer.slot_solver.working_set import _refine_working_set
from isac_common.scenario import load_scenario

SCN = load_scenario('paper')
K = 51                       # RK4 grid points of one 0.5 s slot (0.01 s step)
BINDING_TH = 1e-4            # W: sensing binds at (450, 525) (isotropic gives ~2.5e-5)


def path(p0, v, k=K):
    """Straight slot path from p0 with displacement v over the slot (uniform time grid)."""
    t = np.linspace(0.0, 1.0, k)[:, None]
    return np.asarray(p0, float) + t * np.asarray(v, float)


def steering(pos, q, scn):
    d = float(np.sqrt((pos[0] - q[0]) ** 2 + (pos[1] - q[1]) ** 2 + scn.altitude ** 2))
    n = np.arange(scn.num_antennas)
    return np.exp(1j * np.pi * n * scn.altitude / d), d          # (5)-(6), half-wavelength ULA


def user_channel(pos, m, scn):
    b, d = steering(pos, scn.users[m], scn)
    return np.sqrt(scn.beta0 / d ** scn.path_loss_exponent) * b  # (4), (7)


def weighted_rate(pos, w, gd, scn):
    """sum_m rho_m log2(1 + phi_m), phi_m of (10)."""
    tot = 0.0
    for m in range(scn.num_users):
        g = user_channel(pos, m, scn)
        sig = abs(np.vdot(g, w[m])) ** 2
        interf = sum(abs(np.vdot(g, w[i])) ** 2 for i in range(scn.num_users) if i != m)
        interf += np.vdot(g, gd @ g).real
        tot += scn.user_weights[m] * np.log2(1.0 + sig / (interf + scn.noise_power_w))
    return tot


def gains(pos, S, scn):
    """Theta_r,j of (12) for the transmit covariance S."""
    out = []
    for q in scn.targets:
        b, d = steering(pos, q, scn)
        out.append(np.vdot(b, S @ b).real / d ** scn.path_loss_exponent)
    return np.array(out)


def trapezoid_average(values):
    w = np.ones(len(values))
    w[0] = w[-1] = 0.5
    return float(np.dot(w, values) / w.sum())


def covariance(w, gd):
    return np.einsum('mi,mj->ij', w, w.conj()) + gd


_CACHE: dict = {}


def solve(p, scn):
    key = (p.tobytes(), float(scn.gain_thresholds_w[0]))
    if key not in _CACHE:
        _CACHE[key] = ss.solve_slot(scn, p)
    return _CACHE[key]


@pytest.mark.parametrize('th', [1e-7, BINDING_TH])
def test_slot_objective_and_constraints_brute_force(th) -> None:
    scn = SCN.with_threshold(th)
    p = path((450.0, 525.0), (0.0, -15.0))          # V_max * slot duration: the fastest slot
    res = solve(p, scn)
    assert res.status == 'optimal', res.message
    assert res.num_points == K
    S = covariance(res.w, res.gd)
    P = scn.p_max_w
    assert np.trace(S).real <= P * (1 + 1e-6)
    assert np.linalg.eigvalsh(0.5 * (res.gd + res.gd.conj().T))[0] >= -1e-9 * P
    # (12) at every grid point, and the reported worst point is the worst one
    G = np.array([gains(x, S, scn) for x in p])
    ratio = G / scn.gain_thresholds_w[None, :]
    # designed with the path margin (so that (12) holds between the grid points too); it binds at BINDING_TH
    margin = ss.SolverOptions().path_gain_margin
    assert margin > 0 and ratio.min() >= 1.0 + margin - 1e-6
    if th == BINDING_TH:
        assert ratio.min() <= 1.0 + 2 * margin
    assert res.min_gain_ratio == pytest.approx(ratio.min(), rel=1e-9)
    assert ratio[res.binding_point, res.binding_target] == pytest.approx(ratio.min(), rel=1e-9)
    # the reported rate is the slot average of (11) over every grid point
    rates = np.array([weighted_rate(x, res.w, res.gd, scn) for x in p])
    assert res.weighted_sum_rate == pytest.approx(trapezoid_average(rates), rel=1e-9)
    # holding the beams designed for the slot's start gives a lower slot average
    start = ss.solve_slot(scn, p[0])
    rates_start = np.array([weighted_rate(x, start.w, start.gd, scn) for x in p])
    assert trapezoid_average(rates) > trapezoid_average(rates_start)
    # SCA never lowers the slot rate (the history is of the slot objective on the quadrature points)
    assert np.all(np.diff(res.history) >= -1e-9 * abs(res.history[-1]))


def test_working_set_adds_a_point_violated_between_the_seeds_and_then_it_holds() -> None:
    scn = SCN.with_threshold(BINDING_TH)
    p = path((450.0, 525.0), (0.0, -15.0))
    sl = _slot(scn, p)
    seeds = set(sl.ws)
    assert all(k in (0, K - 1) or k == int(np.argmax(sl.c_all[:, j])) for k, j in seeds)
    res = solve(p, scn)
    assert res.status == 'optimal', res.message
    added = set(res.working_set) - seeds
    assert added, 'the seeds alone already held on the whole path: this test proves nothing'
    # the beams designed with the seed points only violate (12) between them ...
    sl2 = _slot(scn, p)
    start = ss.solve_slot(scn, p[0])                        # designed at p[0]'s constraints only
    S0 = covariance(start.w, start.gd)
    r0 = np.array([gains(x, S0, scn) for x in p]) / scn.gain_thresholds_w[None, :]
    assert r0.min() < 1.0 - 1e-6
    # ... and the refinement adds exactly the most violated point of each violated target
    Ss = S0 / scn.p_max_w
    sl2.ws = [(0, j) for j in range(scn.num_targets)]
    new = _refine_working_set(sl2, Ss, 1e-8)
    for k, j in new:
        assert r0[k, j] == pytest.approx(r0[:, j].min(), rel=1e-9)
        assert r0[k, j] < 1.0
    assert {j for _, j in new} == {j for j in range(scn.num_targets) if r0[:, j].min() < 1.0 - 1e-8}
    # every added pair holds at the slot solution
    S = covariance(res.w, res.gd)
    for k, j in added:
        assert gains(p[k], S, scn)[j] >= scn.gain_thresholds_w[j] * (1 - 1e-6)


def own_matrix(points, weights, m, E, scn):
    """A_m = sum_q omega_q rho_m g_qm g_qm^H / (E_qm sigma^2) (watts): the own term of (28) on a slot."""
    A = 0
    for x, wq, e in zip(points, weights, E):
        g = user_channel(x, m, scn)
        A = A + wq * scn.user_weights[m] * np.outer(g, g.conj()) / (e * scn.noise_power_w)
    return A


def slot_surrogate(points, weights, W, gd, Wk, gdk, scn):
    """sum_q omega_q sum_m rho_m R~_qm^(k) of (28)-(29) in bit/s/Hz, covariances W (M, N, N)."""
    total = 0.0
    for x, wq in zip(points, weights):
        for m in range(scn.num_users):
            g = user_channel(x, m, scn)
            f = lambda X: np.vdot(g, X @ g).real  # noqa: E731
            first = np.log2(sum(f(W[i]) for i in range(scn.num_users)) + f(gd) + scn.noise_power_w)
            E = sum(f(Wk[i]) for i in range(scn.num_users) if i != m) + f(gdk) + scn.noise_power_w
            lin = np.log2(E) + (sum(f(W[i] - Wk[i]) for i in range(scn.num_users) if i != m) + f(gd - gdk)) / (np.log(2) * E)
            total += wq * scn.user_weights[m] * (first - lin)
    return total


@pytest.mark.parametrize('th', [1e-7, BINDING_TH])
def test_proposition_1_on_a_slot_step(th) -> None:
    """One slot step: the conic optimum is (28) averaged over the quadrature points, feasible at
    every grid point; the rank-one beams keep S (so every constraint), G~_d is PSD, and the
    objective drops by sum_m tr(A_m W_m) - lambda_max(W_m^1/2 A_m W_m^1/2) >= 0 (up to the clean-up)."""
    scn = SCN.with_threshold(th)
    p = path((500.0, 420.0), (15.0, 0.0))
    start = ss.solve_slot(scn, p[0])                        # a feasible linearisation point
    wk, gdk = start.w, start.gd
    if gains(p[-1], covariance(wk, gdk), scn).min() < scn.gain_thresholds_w[0]:
        wk, gdk = np.zeros_like(wk), np.eye(scn.num_antennas) * scn.p_max_w / scn.num_antennas
    step = ss.solve_sca_step(scn, p, wk, gdk)
    qi = np.unique(np.round(np.linspace(0, K - 1, ss.SolverOptions().objective_points)).astype(int))
    tq = qi.astype(float)
    wq = np.zeros(len(qi))
    wq[:-1] += 0.5 * np.diff(tq)
    wq[1:] += 0.5 * np.diff(tq)
    wq /= wq.sum()
    pts = p[qi]
    Wk = np.einsum('mi,mj->mij', wk, wk.conj())
    value = slot_surrogate(pts, wq, step.W_sdp, step.gd_sdp, Wk, gdk, scn)
    assert step.solver_value == pytest.approx(value, rel=1e-6)
    S = step.W_sdp.sum(axis=0) + step.gd_sdp
    assert np.min([gains(x, S, scn) / scn.gain_thresholds_w for x in p]) >= 1 - 1e-6
    # rank-one reconstruction: same transmit covariance, PSD G~_d
    S_rec = covariance(step.w, step.gd)
    np.testing.assert_allclose(S_rec, S, atol=1e-6 * scn.p_max_w)
    assert np.linalg.eigvalsh(0.5 * (step.gd + step.gd.conj().T))[0] >= -1e-9 * scn.p_max_w
    # the exact loss of the rank-one step
    E = np.empty((len(pts), scn.num_users))
    for q, x in enumerate(pts):
        for m in range(scn.num_users):
            g = user_channel(x, m, scn)
            E[q, m] = (sum(np.vdot(g, Wk[i] @ g).real for i in range(scn.num_users) if i != m)
                       + np.vdot(g, gdk @ g).real + scn.noise_power_w) / scn.noise_power_w
    loss = 0.0
    for m in range(scn.num_users):
        A = own_matrix(pts, wq, m, E[:, m], scn)
        Wm = step.W_sdp[m]
        lam, Q = np.linalg.eigh(0.5 * (Wm + Wm.conj().T))
        Lw = Q * np.sqrt(np.clip(lam, 0, None))
        top = np.linalg.eigvalsh(Lw.conj().T @ A @ Lw)[-1]
        loss += (np.trace(A @ Wm).real - top) / np.log(2)
    rec = slot_surrogate(pts, wq, np.einsum('mi,mj->mij', step.w, step.w.conj()), step.gd, Wk, gdk, scn)
    assert loss >= -1e-9 * abs(value)
    # the returned beams are that reconstruction after the feasibility clean-up (PSD clipping,
    # power rescale, a repair mixing in at most 1e-3 of the max-min covariance): never above it
    assert rec <= value - loss + 1e-6 * abs(value)
    assert rec >= value - loss - 1e-5 * abs(value)


def test_unreachable_threshold_names_target_point_and_margin() -> None:
    # the max-min gain at (450, 525) over this slot is below 1e-3 W: unreachable somewhere
    scn = SCN.with_threshold(1e-3)
    p = path((450.0, 525.0), (0.0, -15.0))
    res = ss.solve_slot(scn, p)
    assert res.status == 'infeasible'
    assert res.min_gain_ratio < 1.0
    assert f'target {res.binding_target}' in res.message and f'point {res.binding_point}' in res.message
    # the certificate: the returned covariance attains min_gain_ratio at the named point and target
    S = covariance(res.w, res.gd)
    r = np.array([gains(x, S, scn) for x in p]) / scn.gain_thresholds_w[None, :]
    assert r.min() == pytest.approx(res.min_gain_ratio, rel=1e-6)
    assert r[res.binding_point, res.binding_target] == pytest.approx(r.min(), rel=1e-6)
    assert np.trace(S).real <= scn.p_max_w * (1 + 1e-9)
