"""SCA + SDR slot solver (P2.5)^(k) with Proposition 1 (paper Section III-A) on the paper scenario.

What is compared with what:
- One convex step (P2.5)^(k) at the *same* linearisation point solved by Clarabel and by SCS: the
  same optimal value (a convex problem has one optimal value), both feasible, and Proposition 1 on
  both.  Every number is recomputed here from the paper's formulas: (4)-(7) channels, (10)-(12)
  rates and gains, (28)-(29) surrogate, (30)-(32) reconstruction, (25a)-(25b) constraints.
- Converged results (Clarabel): rates (11) and gains (12) recomputed here, constraints, monotone
  SCA, and stationarity (one more convex step from the returned point gains nothing).
No test compares the end points of two SCA paths: the problem is nonconvex, and which stationary
point a path reaches can depend on rounding (CPU, BLAS kernel, solver), so such a comparison fails
on some machines.  No test pins a rate to the value one machine reached.
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from isac_beamformer import slot_solver as ss
from isac_beamformer.slot_solver.feasibility import _max_min_ratio
from isac_beamformer.slot_solver.geometry import _slot
from isac_beamformer.slot_solver.schedule import _worker_init
from isac_common.scenario import load_scenario

SCN = load_scenario('paper')
POSITIONS = [(450.0, 525.0), (500.0, 420.0), (550.0, 525.0)]
BINDING_TH = 1e-4          # W: between isotropic sensing (~2.5e-5 at (450, 525)) and the max-min gain
_CACHE: dict = {}


# The paper's formulas (4)-(12), written independently of isac_beamformer.channel (one home for the
# tests: tests/helpers/paper_formulas.py); (28)-(32) are written below.
sys.path.insert(0, str(Path(__file__).resolve().parents[4] / 'tests' / 'helpers'))
from paper_formulas import covariances, paper_gains, paper_rates, user_channel  # noqa: E402


def surrogate_28(pos, W, gd, Wk, gdk, scn):
    """sum_m rho_m R~_m^(k) of (28), with C_m, D_m and E_m^(k) of (29), at covariances W (M, N, N),
    G_d, linearised at W^(k), G_d^(k)."""
    M = scn.num_users
    total = 0.0
    for m in range(M):
        g = user_channel(pos, m, scn)
        q = lambda X: np.vdot(g, X @ g).real                     # tr(g g^H X)  # noqa: E731
        first = np.log2(sum(q(W[i]) for i in range(M)) + q(gd) + scn.noise_power_w)
        E = sum(q(Wk[i]) for i in range(M) if i != m) + q(gdk) + scn.noise_power_w    # (29)
        lin = np.log2(E) + (sum(q(W[i] - Wk[i]) for i in range(M) if i != m) + q(gd - gdk)) / (np.log(2.0) * E)
        total += scn.user_weights[m] * (first - lin)
    return float(total)


def proposition_1(pos, W, gd, scn):
    """(30)-(32): rank-one w~_m from W_m*, and G~_d; a user with g^H W g ~ 0 (switched off, (30)
    undefined) gets w~_m = 0 and its W_m goes into G~_d by (32)."""
    M, N = W.shape[0], W.shape[1]
    w = np.zeros((M, N), dtype=complex)
    off = ss.SolverOptions().user_off_tol * scn.noise_power_w
    for m in range(M):
        g = user_channel(pos, m, scn)
        q = np.vdot(g, W[m] @ g).real
        if q > off:
            w[m] = W[m] @ g / np.sqrt(q)                          # (30)
    Gt = W.sum(axis=0) + gd - covariances(w).sum(axis=0)         # (31)-(32)
    return w, 0.5 * (Gt + Gt.conj().T)


def assert_feasible(pos, S, scn, tol=1e-6):
    """(25a) power and (25b) every received gain threshold, on the transmit covariance S."""
    P = scn.p_max_w
    assert np.trace(S).real <= P * (1 + tol)
    gains = paper_gains(pos, S, scn)
    assert np.all(gains >= scn.gain_thresholds_w * (1 - tol)), gains / scn.gain_thresholds_w


def min_eig(X):
    return float(np.linalg.eigvalsh(0.5 * (X + X.conj().T))[0])


# ---------------------------------------------------------------------------------------------
# Linearisation points
# ---------------------------------------------------------------------------------------------
def mixed_point(pos, scn, comm_share=0.6):
    """A feasible point with power on every user (interference terms active): maximum-ratio beams,
    comm_share of P_max split evenly, the rest isotropic sensing."""
    M, N, P = scn.num_users, scn.num_antennas, scn.p_max_w
    w = np.stack([user_channel(pos, m, scn) for m in range(M)])
    w = w / np.linalg.norm(w, axis=1, keepdims=True) * np.sqrt(comm_share * P / M)
    return w, np.eye(N, dtype=complex) * (1 - comm_share) * P / N


def solve(pos, scn=SCN, **opt):
    key = (tuple(pos), float(scn.gain_thresholds_w[0]), tuple(sorted(opt.items())))
    if key not in _CACHE:
        _CACHE[key] = ss.solve_slot(scn, np.array(pos), options=ss.SolverOptions(**opt))
    return _CACHE[key]


STEP_CASES = ['slack-mixed', 'binding-start']
# SCS cross-checks the plain full-space SDP with a block for every user (no reduced basis, no KKT
# rounds on its less accurate multipliers); its first-order accuracy needs looser feasibility checks.
SCS = dict(solver='SCS', scs_eps=1e-8, basis_tol=0.0, drop_users=False, feas_tol=1e-6, psd_tol=1e-6)


def step_case(name):
    """(scenario, position, w_k, gd_k).  'slack-mixed': Theta = 1e-7 W, linearised at a point with
    power on every user (interference terms active).  'binding-start': Theta = 1e-4 W, where the
    sensing constraints (25b) bind, linearised at the solver's documented start (no user beams, all
    of P_max in the max-min gain covariance): the first SCA step of that slot."""
    if name == 'slack-mixed':
        pos = np.array([500.0, 420.0])
        return (SCN, pos, *mixed_point(pos, SCN))
    scn = SCN.with_threshold(BINDING_TH)
    pos = np.array([450.0, 525.0])
    t_star, S = _max_min_ratio(_slot(scn, pos), ss.SolverOptions())
    assert t_star > 1.0
    return scn, pos, np.zeros((scn.num_users, scn.num_antennas), complex), S * scn.p_max_w


def step(name, scn=None, **opt):
    """One (P2.5)^(k) solve of a case (cached: several tests read the same step)."""
    key = ('step', name, None if scn is None else float(scn.gain_thresholds_w[0]), tuple(sorted(opt.items())))
    if key not in _CACHE:
        scn0, pos, wk, gdk = step_case(name)
        _CACHE[key] = ss.solve_sca_step(scn or scn0, pos, wk, gdk, ss.SolverOptions(**opt))
    return _CACHE[key]


# ---------------------------------------------------------------------------------------------
# One convex step: Clarabel vs SCS at the same point, and Proposition 1 on both
# ---------------------------------------------------------------------------------------------
def check_step(st: ss.StepResult, pos, scn, wk, gdk) -> float:
    """Everything about one (P2.5)^(k) solution that the paper's formulas determine; returns its
    optimal value (28) recomputed here."""
    P = scn.p_max_w
    Wk = covariances(wk)
    # the solver's optimum is (28) at its solution (up to the solver's tolerance and the projection
    # of its iterate on the PSD cone), and that solution is feasible and PSD
    value = surrogate_28(pos, st.W_sdp, st.gd_sdp, Wk, gdk, scn)
    assert st.solver_value == pytest.approx(value, rel=1e-5, abs=1e-6)
    assert st.surrogate_sdp == pytest.approx(value, rel=1e-9)
    for X in list(st.W_sdp) + [st.gd_sdp]:
        assert min_eig(X) >= -1e-9 * P
    assert_feasible(pos, st.W_sdp.sum(axis=0) + st.gd_sdp, scn)
    # (P2.5) maximises over a set that holds the linearisation point, where (28) = (11) by (A1)
    assert value >= float(paper_rates(pos, wk, gdk, scn) @ scn.user_weights) - 1e-7 * abs(value)
    # Proposition 1: rank-one beams with the same objective and a PSD G~_d, feasible
    w_rec, gd_rec = proposition_1(pos, st.W_sdp, st.gd_sdp, scn)
    assert min_eig(gd_rec) >= -1e-7 * P
    assert surrogate_28(pos, covariances(w_rec), gd_rec, Wk, gdk, scn) == pytest.approx(value, rel=1e-9)
    # the solver's beams are that reconstruction (up to its PSD clipping / 1e-9 power rescale)
    np.testing.assert_allclose(st.w, w_rec, rtol=0, atol=1e-6 * np.sqrt(P))
    np.testing.assert_allclose(st.gd, gd_rec, rtol=0, atol=1e-6 * P)
    assert surrogate_28(pos, covariances(st.w), st.gd, Wk, gdk, scn) == pytest.approx(value, rel=1e-6)
    assert_feasible(pos, covariances(st.w).sum(axis=0) + st.gd, scn)
    return value


@pytest.mark.parametrize('case', STEP_CASES)
def test_one_convex_step_clarabel_and_scs_agree(case) -> None:
    scn, pos, wk, gdk = step_case(case)
    # the surrogate is exact at the linearisation point (A1): a check of the formula written here
    assert surrogate_28(pos, covariances(wk), gdk, covariances(wk), gdk, scn) == pytest.approx(
        float(paper_rates(pos, wk, gdk, scn) @ scn.user_weights), rel=1e-12)
    v_clar = check_step(step(case), pos, scn, wk, gdk)
    v_scs = check_step(step(case, **SCS), pos, scn, wk, gdk)
    assert v_clar == pytest.approx(v_scs, rel=1e-5)
    if case == 'binding-start':   # the sensing constraints (25b) are really active in this case
        for st in (step(case), step(case, **SCS)):
            S = st.W_sdp.sum(axis=0) + st.gd_sdp
            assert np.min(paper_gains(pos, S, scn) / scn.gain_thresholds_w) == pytest.approx(1.0, abs=1e-5)


def test_one_step_full_space_all_users_same_optimum() -> None:
    """The reduced basis and the user dropping are exact reformulations of (P2.5)^(k): the plain
    full-space SDP with a block for every user has the same optimal value at the same point."""
    scn, pos, wk, gdk = step_case('slack-mixed')
    reduced = check_step(step('slack-mixed'), pos, scn, wk, gdk)
    full = check_step(step('slack-mixed', basis_tol=0.0, drop_users=False), pos, scn, wk, gdk)
    assert reduced == pytest.approx(full, rel=1e-6)


def test_one_step_tighter_thresholds_never_raise_the_optimum() -> None:
    """Same point, same objective (28), a smaller feasible set: the optimum cannot increase."""
    scn, pos, wk, gdk = step_case('binding-start')
    v_tight = check_step(step('binding-start'), pos, scn, wk, gdk)
    v_loose = check_step(step('binding-start', SCN), pos, SCN, wk, gdk)
    assert v_tight <= v_loose * (1 + 1e-7)
    assert v_loose > v_tight * (1 + 1e-4)     # and the binding constraints really cost rate here


def test_step_rejects_a_point_of_the_wrong_shape() -> None:
    with pytest.raises(ValueError, match=r'point has shapes \(8, 3\)'):
        ss.solve_sca_step(SCN, np.array([450.0, 525.0]), np.zeros((8, 3)), np.zeros((12, 12)))


# ---------------------------------------------------------------------------------------------
# Converged results (Clarabel) against the paper's formulas
# ---------------------------------------------------------------------------------------------
def assert_valid(res: ss.SlotResult, scn=SCN) -> None:
    """A returned solution: feasible, rates and gains as (11)-(12) give them, monotone SCA."""
    assert res.status == 'optimal', res.message
    P = scn.p_max_w
    pos = res.position
    assert res.prop1_max_rel_error <= 1e-9 and res.prop1_min_eig_gd >= -1e-7
    assert min_eig(res.gd) >= -1e-7 * P and np.allclose(res.gd, res.gd.conj().T)
    S = covariances(res.w).sum(axis=0) + res.gd
    assert_feasible(pos, S, scn, tol=1e-7)
    np.testing.assert_allclose(res.target_gains_w, paper_gains(pos, S, scn), rtol=1e-9)
    rates = paper_rates(pos, res.w, res.gd, scn)
    np.testing.assert_allclose(res.user_rates, rates, rtol=1e-9, atol=1e-12)
    assert res.weighted_sum_rate == pytest.approx(float(rates @ scn.user_weights), rel=1e-9)
    assert res.power_w == pytest.approx(np.trace(S).real, rel=1e-12)
    # SCA: the true sum rate never decreases; the (P2.5)^(k) optimum bounds the next rate (A1)-(A2)
    h = np.array(res.history)
    assert len(h) == res.sca_iterations + 1 and res.sca_iterations >= 1
    assert np.all(np.diff(h) >= -1e-7 * abs(h[-1]))
    assert np.all(np.array(res.surrogate_history) <= h[1:] + 1e-7 * abs(h[-1]))
    assert h[-1] == pytest.approx(res.weighted_sum_rate, rel=1e-9)


def assert_stationary(res: ss.SlotResult, scn=SCN) -> None:
    """A fixed point of the SCA map: one more convex step from the returned beams gains nothing
    beyond the stopping tolerance (a non-converged point gains a lot)."""
    step = ss.solve_sca_step(scn, res.position, res.w, res.gd)
    gain = check_step(step, res.position, scn, res.w, res.gd) - res.weighted_sum_rate
    assert -1e-6 * res.weighted_sum_rate <= gain <= 2e-3 * res.weighted_sum_rate, gain


@pytest.mark.parametrize('pos', POSITIONS)
def test_converged_solution_against_the_paper_formulas(pos) -> None:
    res = solve(pos)
    assert_valid(res)
    assert_stationary(res)
    assert res.weighted_sum_rate > res.history[0]        # from the all-sensing start (rate 0)
    assert res.min_gain_ratio > 10                      # at Theta = 1e-7 W sensing is slack by far
    assert int(np.sum(np.linalg.norm(res.w, axis=1) > 0)) >= 1


def test_binding_regime() -> None:
    scn = SCN.with_threshold(BINDING_TH)
    res = solve((450.0, 525.0), scn)
    assert_valid(res, scn)
    assert_stationary(res, scn)
    assert res.min_gain_ratio == pytest.approx(1.0, abs=1e-4)     # sensing active


def test_infeasible_threshold_and_just_below() -> None:
    pos = np.array([450.0, 525.0])
    sl = _slot(SCN, pos)
    t_star, S_star = _max_min_ratio(sl, ss.SolverOptions())
    theta_max = 1e-7 * t_star                       # largest uniform threshold reachable with P_max
    assert 1e-4 < theta_max < 1e-3
    # the max-min covariance is feasible and reaches theta_max at its worst target, by (12)
    g = paper_gains(pos, S_star * SCN.p_max_w, SCN)
    assert np.min(g) == pytest.approx(theta_max, rel=1e-6) and np.trace(S_star).real == pytest.approx(1.0)
    bad = ss.solve_slot(SCN.with_threshold(1.05 * theta_max), pos)
    assert bad.status == 'infeasible'
    assert bad.min_gain_ratio == pytest.approx(1 / 1.05, rel=1e-5)
    assert bad.min_gain_ratio == pytest.approx(float(np.min(bad.target_gains_w / bad.gain_thresholds_w)), rel=1e-6)
    assert bad.power_w == pytest.approx(SCN.p_max_w, rel=1e-6)
    scn_ok = SCN.with_threshold(0.97 * theta_max)
    good = ss.solve_slot(scn_ok, pos)
    assert_valid(good, scn_ok)
    assert good.min_gain_ratio == pytest.approx(1.0, abs=1e-4)     # sensing constraints active
    assert good.weighted_sum_rate > 0


def test_warm_start_and_infeasible_warm_start() -> None:
    cold = solve((450.0, 525.0))
    pos = np.array([453.0, 523.0])
    warm = ss.solve_slot(SCN, pos, warm_start=cold)
    assert_valid(warm)
    assert_stationary(warm)
    # the SCA really started from the neighbour's beams: its first rate is theirs, here, by (11)
    assert 'warm start infeasible' not in warm.message
    assert warm.history[0] == pytest.approx(float(paper_rates(pos, cold.w, cold.gd, SCN) @ SCN.user_weights),
                                            rel=1e-7)
    # a warm start that violates the thresholds here is replaced by the feasible default start
    scn = SCN.with_threshold(BINDING_TH)
    res = ss.solve_slot(scn, np.array([450.0, 525.0]), warm_start=(np.zeros((8, 12)), np.zeros((12, 12))),
                        options=ss.SolverOptions(max_iterations=1))     # the start is all this checks
    assert_valid(res, scn)
    assert 'warm start infeasible' in res.message
    assert res.history[0] == 0.0                                   # default start: no user beams


def test_schedule_order_chaining_and_worker_count() -> None:
    t = np.linspace(0.0, 1.0, 5)
    pos = np.stack([450 + 100 * t, 525 - 60 * np.sin(np.pi * t)], axis=1)
    chunk = 2                   # 3 chunks: 2 and 3 workers really differ
    two = ss.solve_schedule(SCN, pos, workers=2, chunk_size=chunk)
    three = ss.solve_schedule(SCN, pos, workers=3, chunk_size=chunk)
    assert [tuple(r.position) for r in two] == [tuple(p) for p in pos]
    # The chunks (and so the warm-start chains) do not depend on the worker count: the same
    # worker processes compute bit-identical results.  (A worker is not compared with the parent
    # process: its BLAS threading can differ, and rounding can move a nonconvex path.)
    for a, b in zip(two, three):
        assert a.status == b.status == 'optimal'
        assert a.weighted_sum_rate == b.weighted_sum_rate
        assert np.array_equal(a.w, b.w) and np.array_equal(a.gd, b.gd)
    for n, r in enumerate(two):
        assert_valid(r)
        if n % chunk == 0:     # a chunk starts from the documented default start (no user beams)
            assert r.history[0] == 0.0
        else:                  # inside a chunk: warm-started from the previous slot's beams
            prev = two[n - 1]
            assert r.history[0] == pytest.approx(float(paper_rates(pos[n], prev.w, prev.gd, SCN) @ SCN.user_weights),
                                                 rel=1e-7)
    with pytest.raises(ValueError, match='warm_starts has 1 entries for 5 positions'):
        ss.solve_schedule(SCN, pos, warm_starts=[None])


def test_worker_processes_run_one_blas_thread() -> None:
    """The pool's initializer limits the OpenBLAS numpy already loaded (environment variables
    set after the load would not): asked from inside a worker, every OpenBLAS has one thread."""
    import multiprocessing as mp
    from isac_common.accel import blas_thread_counts
    if not blas_thread_counts():
        pytest.skip('no OpenBLAS loaded in this process')
    method = 'forkserver' if 'forkserver' in mp.get_all_start_methods() else 'spawn'
    with mp.get_context(method).Pool(1, initializer=_worker_init) as pool:
        counts = pool.apply(blas_thread_counts)
    assert counts and all(c == 1 for c in counts), counts
