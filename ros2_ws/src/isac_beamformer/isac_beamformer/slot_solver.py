"""Per-slot ISAC beamforming: SCA + SDR of (P2.5)^(k) with Proposition 1 (paper Section III-A).

For one UAV position the slot problem (P2.2n) maximises sum_m rho_m R_m (11) over beams w_m and
the sensing covariance G_d subject to the power budget (24a)/(25a) and the received beam-pattern
gain thresholds (24b)/(25b), eq. (12).  With W_m = w_m w_m^H it becomes (P2.3); the SCA step
(P2.4)^(k) replaces -log2(I_m + sigma^2) by its linearisation (28) at the current point, with
E_m^(k) of (29); dropping the rank constraint gives the convex SDP (P2.5)^(k).  Proposition 1,
eqs. (30)-(32), turns its solution into rank-one beams with the same objective; every solve is
checked numerically (rank one, G_d PSD, objective equal, feasibility re-verified).

Internals (all exact reformulations, documented where used):
- Scaling: powers by P_max and channel gains by the noise, X = W / P_max, h_m = g_m sqrt(P_max)/sigma,
  a_j = b_j / sqrt(N), c_j = Theta_j d_j^alpha / (P_max N).  Then tr(sum X + G) <= 1 and
  a_j^H S a_j >= c_j.  Each log argument is divided by E_m^(k) (helps the conic solver's residuals).
- Reduced space: every quadratic form of the problem is h^H X h or a^H X a, so components of X
  orthogonal to span{h_m, a_j} only spend power: the optimum lies in that span.  X = U Y U^H with an
  orthonormal basis U (N x r) of the numerically significant part of the span (relative SVD
  tolerance ``basis_tol``), mixed by a fixed-seed random unitary (an SVD-ordered basis made
  Clarabel unstable).  Forms through U are evaluated exactly; the truncation can only cost
  optimality, and the KKT check below detects it (then the full basis is used).
- Real embedding without structure constraints: a Hermitian r x r Y is represented by any real PSD
  Z (2r x 2r); every functional used is invariant under Z -> J Z J^T, so Y = (Z11 + Z22)/2 +
  i (Z21 - Z12)/2 is PSD with the same values (no equality constraints needed).
- Only users that receive power get a PSD block.  After each solve the full-space KKT conditions
  (dual matrices built from the solver's multipliers) are checked for every user without a block
  and for directions outside the basis; a violation adds the user / the full basis and re-solves,
  so the step is the step of the full (P2.5)^(k).
"""
from __future__ import annotations

import multiprocessing as mp
import os
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import cvxpy as cp
import numpy as np

from . import channel
from .scenario import Scenario

LN2 = float(np.log(2.0))


class SolverError(RuntimeError):
    """Conic solver failure that retries could not repair."""


@dataclass(frozen=True)
class SolverOptions:
    """Tuning of :func:`solve_slot`; defaults are the ones tested on the paper scenario."""

    rel_tol: float = 1e-4             # stop when |R_k - R_{k-1}| <= rel_tol * |R_k| (true sum rate)
    max_iterations: int = 60          # SCA iterations cap
    solver: str = 'CLARABEL'          # 'CLARABEL' or 'SCS' (cross-check)
    scs_eps: float = 1e-9
    basis_tol: float = 1e-6           # relative SVD tolerance of the reduced space (0: full space)
    drop_users: bool = True           # PSD blocks only for users that get power (KKT-checked)
    user_off_tol: float = 1e-9        # g^H W g / sigma^2 below this: user switched off in (30)
    active_sinr_tol: float = 1e-4     # users below this SINR get no PSD block in the next SDP
    max_add_users: int = 3            # users added per KKT round (small SDPs beat one 8-user SDP)
    kkt_tol: float = 1e-6             # relative tolerance of the KKT eigenvalue checks
    psd_tol: float = 1e-7             # smallest eigenvalue of G_d allowed, relative to P_max
    feas_tol: float = 1e-7            # relative slack allowed on power and sensing constraints
    seed: int = 20240601              # seed of the basis-mixing unitary
    max_retries: int = 3
    record_history: bool = True


@dataclass
class SlotResult:
    """Beamforming of one slot, in the paper's units (W, bit/s/Hz).

    ``w`` (M, N): row m is w_m; ``gd`` (N, N): G_d.  ``status``: 'optimal', 'infeasible' (thresholds
    unreachable with P_max: ``min_gain_ratio`` is then the largest achievable min_j Theta_r,j /
    Theta_j^th, and the beams are the max-min sensing covariance) or 'error'.
    """

    position: np.ndarray
    w: np.ndarray
    gd: np.ndarray
    user_rates: np.ndarray
    weighted_sum_rate: float
    target_gains_w: np.ndarray
    gain_thresholds_w: np.ndarray
    power_w: float
    status: str
    message: str
    sca_iterations: int
    solve_time_s: float
    min_gain_ratio: float
    sdp_solves: int = 0
    sdp_time_s: float = 0.0
    history: list = field(default_factory=list)        # true weighted sum rate after each iteration
    surrogate_history: list = field(default_factory=list)  # (P2.5)^(k) optimum value per iteration
    prop1_max_rel_error: float = 0.0   # max over solves of |obj(30)-(32) - obj(SDP)| / |obj|
    prop1_min_eig_gd: float = 0.0      # min over solves of lambda_min(G_d~) / P_max before clipping
    active_users: tuple = ()

    @property
    def ok(self) -> bool:
        return self.status == 'optimal'


# ----------------------------------------------------------------------------------------------
# Scaled slot geometry
# ----------------------------------------------------------------------------------------------
@dataclass
class _Slot:
    scn: Scenario
    pos: np.ndarray
    h: np.ndarray        # (M, N) scaled user channels
    a: np.ndarray        # (J, N) unit-norm target steering vectors
    c: np.ndarray        # (J,) scaled thresholds
    gain_scale: np.ndarray  # (J,) Theta_r,j = gain_scale_j * a_j^H S_scaled a_j
    rho: np.ndarray


def _slot(scn: Scenario, pos: np.ndarray) -> _Slot:
    pos = np.asarray(pos, dtype=float).reshape(2)
    g = channel.channels(pos, scn)
    h = g * np.sqrt(scn.p_max_w / scn.noise_power_w)
    d, _ = channel.distances(pos, scn.targets, scn.altitude)
    d = d[0]
    a = channel.steering_vectors(pos, scn.targets, scn) / np.sqrt(scn.num_antennas)
    gain_scale = scn.p_max_w * scn.num_antennas * d ** (-scn.path_loss_exponent)
    c = scn.gain_thresholds_w / gain_scale
    return _Slot(scn, pos, h, a, c, gain_scale, np.asarray(scn.user_weights, dtype=float))


def _qf(v: np.ndarray, X: np.ndarray) -> np.ndarray:
    """v_k^H X v_k for rows v_k (K, N) and one X, or per-matrix X (K, N, N)."""
    if X.ndim == 2:
        return np.einsum('kn,nl,kl->k', v.conj(), X, v).real
    return np.einsum('kn,knl,kl->k', v.conj(), X, v).real


def _forms(sl: _Slot, Xs: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """own_m = h_m^H X_m h_m and total_m = h_m^H (sum X + G) h_m (noise units)."""
    S = Xs.sum(axis=0) + G
    return _qf(sl.h, Xs), _qf(sl.h, S)


def _true_rate(sl: _Slot, Xs: np.ndarray, G: np.ndarray) -> tuple[float, np.ndarray]:
    """Weighted sum rate (11) and per-user rates at covariances (scaled)."""
    own, tot = _forms(sl, Xs, G)
    r = (np.log1p(tot) - np.log1p(tot - own)) / LN2
    return float(r @ sl.rho), r


def _surrogate(sl: _Slot, Xs: np.ndarray, G: np.ndarray, E: np.ndarray) -> float:
    """sum_m rho_m R~_m^(k) of eq. (28) with E_m^(k) of (29), in bit/s/Hz."""
    own, tot = _forms(sl, Xs, G)
    interf = tot - own + 1.0
    return float(sl.rho @ (np.log(tot + 1.0) - np.log(E) - (interf - E) / E) / LN2)


def _interference_point(sl: _Slot, Xs: np.ndarray, G: np.ndarray) -> np.ndarray:
    """E_m^(k) of eq. (29) in noise units (interference + 1)."""
    own, tot = _forms(sl, Xs, G)
    return tot - own + 1.0


# ----------------------------------------------------------------------------------------------
# Reduced basis and real embedding
# ----------------------------------------------------------------------------------------------
def _mixing_unitary(r: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed + 7919 * r)
    q, rr = np.linalg.qr(rng.normal(size=(r, r)) + 1j * rng.normal(size=(r, r)))
    return q * (np.diag(rr) / np.abs(np.diag(rr)))


def _basis(vectors: np.ndarray, tol: float, seed: int) -> np.ndarray:
    """Orthonormal basis (N, r) of span of the rows of ``vectors`` (each normalised) at relative tol."""
    n = vectors.shape[1]
    if tol <= 0:
        return _mixing_unitary(n, seed)
    v = vectors / np.linalg.norm(vectors, axis=1, keepdims=True)
    u, s, _ = np.linalg.svd(v.T, full_matrices=False)
    r = int(np.sum(s > tol * s[0]))
    return u[:, :r] @ _mixing_unitary(r, seed)


def _functionals(vecs: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Rows F_k (flattened 2r x 2r) with tr(F_k Z) = (U^H v_k)^H Y (U^H v_k) for the embedding Z of Y."""
    p = vecs @ U.conj()                  # (K, r): rows U^H v_k
    u = np.concatenate([p.real, p.imag], axis=1)
    v = np.concatenate([-p.imag, p.real], axis=1)
    F = 0.5 * (u[:, :, None] * u[:, None, :] + v[:, :, None] * v[:, None, :])
    return F.reshape(len(vecs), -1)


def _unembed(Z: np.ndarray, U: np.ndarray) -> np.ndarray:
    """Full-space Hermitian PSD X = U Y U^H from the real 2r x 2r block Z.

    Z is first projected on the PSD cone: interior-point iterates can end with eigenvalues of
    about -1e-10 which, times |h|^2 ~ 1e4, would make h^H W h negative and (30) undefined."""
    r = U.shape[1]
    lam, Q = np.linalg.eigh(0.5 * (Z + Z.T))
    Z = (Q * np.clip(lam, 0.0, None)) @ Q.T
    Y = 0.5 * (Z[:r, :r] + Z[r:, r:]) + 0.5j * (Z[r:, :r] - Z[:r, r:])
    X = U @ Y @ U.conj().T
    return 0.5 * (X + X.conj().T)


def _embed(X: np.ndarray, U: np.ndarray) -> np.ndarray:
    Y = U.conj().T @ X @ U
    return np.block([[Y.real, -Y.imag], [Y.imag, Y.real]])


# ----------------------------------------------------------------------------------------------
# Conic problems, built once per shape (DPP) and re-solved with new parameter values
# ----------------------------------------------------------------------------------------------
class _SCAProblem:
    """(P2.5)^(k) in the reduced, scaled, real-embedded form with ``n_active`` user blocks."""

    def __init__(self, r: int, n_active: int, rho: np.ndarray, n_targets: int) -> None:
        n2, M = 2 * r, len(rho)
        self.r, self.n_active = r, n_active
        # Blocks for the active users only; G_d gets a block only when no user is active: moving
        # G_d into any W_i keeps S = sum W + G_d (so power and sensing) and raises (28) by
        # rho_i h_i^H G_d h_i / E_i >= 0, hence some optimum of (P2.5)^(k) has G_d = 0.
        self.Z = [cp.Variable((n2, n2), PSD=True) for _ in range(max(n_active, 1))]
        zs = self.Z[0] if len(self.Z) == 1 else sum(self.Z)
        vs = cp.vec(zs, order='C')
        self.Hs = cp.Parameter((M, n2 * n2))          # rows: h_m functionals / E_m
        self.Ho = cp.Parameter((max(n_active, 1), n2 * n2))  # rho_m h_m functionals / E_m, active m
        self.lin = cp.Parameter(n2 * n2)              # sum_m rho_m h_m functional / E_m
        self.e = cp.Parameter(M, nonneg=True)         # 1 / E_m
        self.B = cp.Parameter((n_targets, n2 * n2))
        self.c = cp.Parameter(n_targets)
        s = self.Hs @ vs
        own = 0
        for i in range(n_active):
            own = own + self.Ho[i] @ cp.vec(self.Z[i], order='C')
        obj = cp.sum(cp.multiply(rho, cp.log(s + self.e))) - self.lin @ vs + own
        self.cons = [cp.trace(zs) <= 2.0, self.B @ vs >= self.c]
        self.prob = cp.Problem(cp.Maximize(obj), self.cons)
        assert self.prob.is_dpp()


class _MaxMinProblem:
    """max t s.t. a_j^H S a_j >= t c_j, tr S <= 1, S PSD (reduced, embedded): sensing feasibility."""

    def __init__(self, r: int, n_targets: int) -> None:
        n2 = 2 * r
        self.Z = cp.Variable((n2, n2), PSD=True)
        self.t = cp.Variable()
        self.B = cp.Parameter((n_targets, n2 * n2))   # rows pre-divided by c_j
        vs = cp.vec(self.Z, order='C')
        self.prob = cp.Problem(cp.Maximize(self.t), [cp.trace(self.Z) <= 2.0, self.B @ vs >= self.t])


_CACHE: dict = {}


def _sca_problem(r: int, n_active: int, rho: np.ndarray, n_targets: int) -> _SCAProblem:
    key = ('sca', r, n_active, rho.tobytes(), n_targets)
    if key not in _CACHE:
        _CACHE[key] = _SCAProblem(r, n_active, rho, n_targets)
    return _CACHE[key]


def _maxmin_problem(r: int, n_targets: int) -> _MaxMinProblem:
    key = ('maxmin', r, n_targets)
    if key not in _CACHE:
        _CACHE[key] = _MaxMinProblem(r, n_targets)
    return _CACHE[key]


def _solve_conic(prob: cp.Problem, opts: SolverOptions, attempt: int) -> str:
    """Solve; returns cvxpy status.  Attempts > 0 vary the solver settings."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        try:
            if opts.solver.upper() == 'SCS':
                prob.solve(solver=cp.SCS, warm_start=False, eps_abs=opts.scs_eps, eps_rel=opts.scs_eps,
                           max_iters=200000 * (attempt + 1), acceleration_lookback=0 if attempt else 10)
            else:
                kw: dict[str, Any] = {}
                if attempt == 1:
                    kw = dict(max_iter=400, static_regularization_constant=1e-7)
                elif attempt >= 2:
                    kw = dict(max_iter=400, equilibrate_enable=False)
                # warm_start=False: cvxpy would otherwise update a cached Clarabel instance, whose
                # results then depend on the solve history (not deterministic across workers)
                prob.solve(solver=cp.CLARABEL, warm_start=False, **kw)
        except cp.error.SolverError:
            return 'solver_error'
    return str(prob.status)


# ----------------------------------------------------------------------------------------------
# Proposition 1 and verification
# ----------------------------------------------------------------------------------------------
@dataclass
class _Point:
    """Scaled iterate: rank-one beams V (M, N) (W_m = v_m v_m^H), sensing covariance G (N, N)."""

    V: np.ndarray
    G: np.ndarray

    @property
    def Xs(self) -> np.ndarray:
        return _rank_one(self.V)


def _active_users(sl: _Slot, V: np.ndarray, G: np.ndarray, opts: SolverOptions) -> list[int]:
    """Users whose SINR exceeds ``active_sinr_tol``: they keep a PSD block in the next SDP.
    Interior-point solutions leave every user a little power; a wrongly dropped user is put back
    by the KKT check, so this only decides the problem size, not the answer."""
    own, tot = _forms(sl, _rank_one(V), G)
    sinr = own / (tot - own + 1.0)
    return [m for m in range(sl.h.shape[0]) if sinr[m] > opts.active_sinr_tol]


def _reconstruct(sl: _Slot, Xs: np.ndarray, G: np.ndarray, opts: SolverOptions
                 ) -> tuple[np.ndarray, np.ndarray, float]:
    """Proposition 1, eqs. (30)-(32).  Returns beams V (M, N), G~ (before clipping), lambda_min(G~).

    Switched-off users (h_m^H W_m h_m <= user_off_tol, the division in (30) is undefined): w~_m = 0
    and their whole W_m goes into G~ by (32); this changes the (28) objective by at most
    rho_m * user_off_tol / E_m, i.e. nothing at the solver's precision.
    """
    M, N = Xs.shape[0], Xs.shape[1]
    V = np.zeros((M, N), dtype=complex)
    for m in range(M):
        Xh = Xs[m] @ sl.h[m]
        q = float(np.real(sl.h[m].conj() @ Xh))
        if q > opts.user_off_tol:
            V[m] = Xh / np.sqrt(q)                                  # (30)
    Gt = Xs.sum(axis=0) + G - V.T @ V.conj()                       # (32) with (31)
    Gt = 0.5 * (Gt + Gt.conj().T)
    lam_min = float(np.linalg.eigvalsh(Gt)[0])
    return V, Gt, lam_min


def _clip_psd(G: np.ndarray) -> np.ndarray:
    lam, Q = np.linalg.eigh(G)
    lam = np.clip(lam, 0.0, None)
    out = (Q * lam) @ Q.conj().T
    return 0.5 * (out + out.conj().T)


def _rank_one(V: np.ndarray) -> np.ndarray:
    return V[:, :, None] * V[:, None, :].conj()


def _feasibility(sl: _Slot, Xs: np.ndarray, G: np.ndarray) -> tuple[float, np.ndarray]:
    """Relative slack of the power constraint (25a) and of every sensing constraint (25b)."""
    S = Xs.sum(axis=0) + G
    p_slack = 1.0 - float(np.trace(S).real)
    gains = _qf(sl.a, S)
    with np.errstate(divide='ignore', invalid='ignore'):
        s_slack = np.where(sl.c > 0, gains / np.where(sl.c > 0, sl.c, 1.0) - 1.0, np.inf)
    return p_slack, s_slack


def _make_feasible(sl: _Slot, V: np.ndarray, G: np.ndarray, opts: SolverOptions
                   ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Scale down a tiny power excess (from clipping / solver tolerance); report feasibility."""
    Xs = _rank_one(V)
    p_slack, s_slack = _feasibility(sl, Xs, G)
    if p_slack < 0:
        f = 1.0 / (1.0 - p_slack)
        V, G = V * np.sqrt(f), G * f
        Xs = _rank_one(V)
        p_slack, s_slack = _feasibility(sl, Xs, G)
    ok = p_slack >= -opts.feas_tol and bool(np.all(s_slack >= -opts.feas_tol))
    return V, G, ok


# ----------------------------------------------------------------------------------------------
# Sensing feasibility and initial point
# ----------------------------------------------------------------------------------------------
def _max_min_ratio(sl: _Slot, opts: SolverOptions) -> tuple[float, np.ndarray]:
    """Largest t with a_j^H S a_j >= t c_j for all j under tr S <= 1 (scaled), and its S."""
    pos_j = sl.c > 0
    if not np.any(pos_j):
        return np.inf, np.eye(sl.h.shape[1]) / sl.h.shape[1]
    N = sl.h.shape[1]
    iso = np.eye(N) / N
    # isotropic covariance: a_j^H (I/N) a_j = 1/N for unit a_j
    t_iso = float(np.min(1.0 / N / sl.c[pos_j]))
    U = _basis(sl.a[pos_j], 1e-9, opts.seed)
    pr = _maxmin_problem(U.shape[1], int(pos_j.sum()))
    pr.B.value = _functionals(sl.a[pos_j], U) / sl.c[pos_j, None]
    for attempt in range(opts.max_retries):
        st = _solve_conic(pr.prob, opts, attempt)
        if st == 'optimal':
            break
    else:
        return t_iso, iso      # isotropic is a valid (lower-bound) certificate
    S = _clip_psd(_unembed(pr.Z.value, U))
    S = S / max(float(np.trace(S).real), 1e-300)
    t = float(np.min(_qf(sl.a[pos_j], S) / sl.c[pos_j]))
    if t_iso >= t:
        return t_iso, iso
    return t, S


def _initial_point(sl: _Slot, S_sense: np.ndarray, t_sense: float) -> _Point:
    """Documented feasible start: all of P_max in the sensing covariance G_d, no user beams.

    S_sense is isotropic (I/N) when that meets every threshold, else the max-min gain covariance;
    both have tr = P_max and meet the thresholds (t_sense >= 1).  Starting from here the SCA
    reached the better stationary points seen on the paper scenario (32.84 / 22.27), whereas a start
    with power on maximum-ratio beams to all users stalled in a worse one at (500, 420).
    """
    M, N = sl.h.shape
    return _Point(np.zeros((M, N), complex), np.asarray(S_sense, dtype=complex))


def _point_from_warm(sl: _Slot, warm: Any, opts: SolverOptions) -> _Point | None:
    """Warm start from a SlotResult or (w, gd) in watts; None if not feasible at this position."""
    if isinstance(warm, SlotResult):
        w, gd = warm.w, warm.gd
    else:
        w, gd = warm
    P = sl.scn.p_max_w
    V = np.asarray(w, dtype=complex) / np.sqrt(P)
    G = np.asarray(gd, dtype=complex) / P
    if V.shape != sl.h.shape or G.shape != (sl.h.shape[1],) * 2 or not np.all(np.isfinite(V)):
        return None
    G = _clip_psd(0.5 * (G + G.conj().T))
    V, G, ok = _make_feasible(sl, V, G, opts)
    if not ok:
        return None
    return _Point(V, G)


# ----------------------------------------------------------------------------------------------
# One SCA step
# ----------------------------------------------------------------------------------------------
@dataclass
class _StepInfo:
    surrogate_sdp: float
    surrogate_rec: float
    lam_min: float
    sdp_solves: int
    sdp_time: float
    messages: list


def _kkt_violations(sl: _Slot, E: np.ndarray, Xs: np.ndarray, G: np.ndarray, lam: float,
                    mu: np.ndarray, active: Sequence[int], opts: SolverOptions
                    ) -> tuple[list[int], bool]:
    """Full-space KKT check of a reduced (P2.5)^(k) solution.

    Z_G = lam I - sum_j mu_j a_j a_j^H - grad_G f must be PSD (else the basis truncation matters),
    and for every user without a block Z_m = Z_G - rho_m h_m h_m^H / E_m must be PSD (else W_m = 0
    is not optimal).  Returns (users to add, basis insufficient).
    """
    own, tot = _forms(sl, Xs, G)
    s = tot / E
    coef = sl.rho / E * (1.0 / (s + 1.0 / E) - 1.0)      # d f / d(h_m^H S h_m)
    hh = sl.h[:, :, None] * sl.h[:, None, :].conj()
    grad_G = np.einsum('m,mnl->nl', coef, hh)
    aa = sl.a[:, :, None] * sl.a[:, None, :].conj()
    N = sl.h.shape[1]
    ZG = lam * np.eye(N) - np.einsum('j,jnl->nl', mu, aa) - grad_G
    ZG = 0.5 * (ZG + ZG.conj().T)
    lamZ, Q = np.linalg.eigh(ZG)
    scale = max(abs(lam), float(np.max(sl.rho / E * np.sum(np.abs(sl.h) ** 2, axis=1))) * 1e-3, 1e-12)
    basis_bad = lamZ[0] < -opts.kkt_tol * scale * 10
    viol = []
    for m in range(sl.h.shape[0]):
        if m in active:
            continue
        cm = sl.rho[m] / E[m]
        Zm = ZG - cm * hh[m]
        lm = float(np.linalg.eigvalsh(0.5 * (Zm + Zm.conj().T))[0])
        ref = max(scale, cm * float(np.sum(np.abs(sl.h[m]) ** 2)))
        if lm < -opts.kkt_tol * ref:
            viol.append((lm / ref, m))
    return [m for _, m in sorted(viol)], bool(basis_bad)


def _level_basis(sl: _Slot, level: int, opts: SolverOptions, seed: int) -> np.ndarray:
    """Reduced basis of increasing size: 0 = user channels only, 1 = users + targets, 2 = full C^N.

    With slack sensing (mu = 0) the KKT conditions put the range of every optimal W_m in the top
    eigenspace of sum_m coef_m h_m h_m^H, i.e. in span{h_m}: level 0 is exact then, and smaller."""
    if level >= 2 or opts.basis_tol <= 0:
        return _basis(sl.h, 0.0, seed)
    vecs = sl.h if level == 0 else np.concatenate([sl.h, sl.a], axis=0)
    return _basis(vecs, opts.basis_tol, seed)


def _sca_step(sl: _Slot, pt: _Point, level: int, active: list[int], opts: SolverOptions
              ) -> tuple[_Point, list[int], int, _StepInfo]:
    """Solve (P2.5)^(k) at linearisation point ``pt``; Prop. 1 reconstruction; verification.

    The reduced problem is escalated (bigger basis) on solver failure or a full-space KKT
    violation, and users are added while their KKT condition fails, so the accepted solution is
    optimal for the full (P2.5)^(k) to the checks' tolerance."""
    E = _interference_point(sl, pt.Xs, pt.G)
    M = sl.h.shape[0]
    msgs: list[str] = []
    n_solves, t_sdp = 0, 0.0
    if opts.basis_tol <= 0:
        level = 2
    while True:
        act = sorted(active) if opts.drop_users else list(range(M))
        status = 'unsolved'
        for attempt in range(opts.max_retries):
            # attempt 1 re-mixes the basis (same span, different conditioning)
            U = _level_basis(sl, level, opts, opts.seed + (1 + n_solves if attempt else 0))
            pr = _sca_problem(U.shape[1], len(act), sl.rho, len(sl.c))
            Fh = _functionals(sl.h, U)
            pr.Hs.value = Fh / E[:, None]
            pr.Ho.value = (Fh[act] * (sl.rho[act] / E[act])[:, None]) if act else np.zeros((1, Fh.shape[1]))
            pr.lin.value = (sl.rho / E) @ Fh
            pr.e.value = 1.0 / E
            pr.B.value = _functionals(sl.a, U)
            pr.c.value = sl.c
            t0 = time.perf_counter()
            status = _solve_conic(pr.prob, opts, attempt)
            t_sdp += time.perf_counter() - t0
            n_solves += 1
            if status == 'optimal':
                break
            if level < 2 and status.startswith('infeasible'):
                break                       # the reduced space cannot meet the thresholds
            msgs.append(f'{opts.solver} returned {status} (attempt {attempt + 1}), retrying')
        if status != 'optimal':
            if level < 2:
                level += 1
                msgs.append(f'{status} in reduced space: basis level {level}')
                continue
            raise SolverError(f'(P2.5) solve failed after {opts.max_retries} attempts: {status}')
        Zv = [z.value for z in pr.Z]
        Xs = np.zeros((M,) + (sl.h.shape[1],) * 2, dtype=complex)
        G = np.zeros(Xs.shape[1:], dtype=complex)
        for i, m in enumerate(act):
            Xs[m] = _unembed(Zv[i], U)
        if not act:
            G = _unembed(Zv[0], U)
        lam = 2.0 * float(pr.cons[0].dual_value)
        mu = np.asarray(pr.cons[1].dual_value, dtype=float).reshape(-1)
        add, basis_bad = _kkt_violations(sl, E, Xs, G, lam, mu, act, opts)
        if add and opts.drop_users:
            add = add[:opts.max_add_users]
            active = sorted(set(active) | set(add))
            msgs.append(f'KKT: users {add} added')
            continue
        if basis_bad and level < 2:
            level += 1
            msgs.append(f'KKT: reduced basis insufficient, basis level {level}')
            continue
        break
    sur_sdp = _surrogate(sl, Xs, G, E)
    V, Gt, lam_min = _reconstruct(sl, Xs, G, opts)
    sur_rec = _surrogate(sl, _rank_one(V), Gt, E)
    if lam_min < -opts.psd_tol:
        raise SolverError(f'Proposition 1: G_d~ has eigenvalue {lam_min:.3e} P_max < -{opts.psd_tol:g} P_max')
    Gt = _clip_psd(Gt)
    V, Gt, ok = _make_feasible(sl, V, Gt, opts)
    if not ok:
        raise SolverError('reconstructed beams violate the power or sensing constraints')
    new_active = _active_users(sl, V, Gt, opts)
    info = _StepInfo(sur_sdp, sur_rec, lam_min, n_solves, t_sdp, msgs)
    return _Point(V, Gt), new_active, level, info


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------
def _result(sl: _Slot, V: np.ndarray, G: np.ndarray, **kw: Any) -> SlotResult:
    scn = sl.scn
    P = scn.p_max_w
    w, gd = V * np.sqrt(P), G * P
    rates = channel.user_rates(sl.pos, w, gd, scn)
    gains = channel.beam_pattern_gains(sl.pos, w, gd, scn)
    th = scn.gain_thresholds_w
    with np.errstate(divide='ignore', invalid='ignore'):
        ratio = float(np.min(gains[th > 0] / th[th > 0])) if np.any(th > 0) else float('inf')
    kw.setdefault('min_gain_ratio', ratio)
    return SlotResult(position=sl.pos.copy(), w=w, gd=gd, user_rates=rates,
                      weighted_sum_rate=float(rates @ scn.user_weights), target_gains_w=gains,
                      gain_thresholds_w=np.array(th), power_w=float(np.sum(np.abs(w) ** 2) + np.trace(gd).real),
                      **kw)


def solve_slot(scn: Scenario, position: np.ndarray, warm_start: Any = None,
               options: SolverOptions | None = None) -> SlotResult:
    """Solve (P2.2n) at one UAV position by SCA over (P2.5)^(k) (eqs. (25)-(32)).

    ``warm_start``: a :class:`SlotResult` or ``(w, gd)`` in watts (e.g. the neighbouring slot); used
    when feasible at this position, else the documented feasible start of :func:`_initial_point`.
    Never raises on infeasible thresholds or solver trouble: see ``status`` / ``message``.
    """
    opts = options or SolverOptions()
    t_start = time.perf_counter()
    sl = _slot(scn, position)
    M, N = sl.h.shape
    # sensing feasibility first: max-min gain ratio (only when isotropic sensing does not suffice)
    pos_j = sl.c > 0
    t_iso = float(np.min(1.0 / N / sl.c[pos_j])) if np.any(pos_j) else np.inf
    if t_iso >= 1.0:
        t_sense, S_sense = t_iso, np.eye(N) / N
    else:
        t_sense, S_sense = _max_min_ratio(sl, opts)
    if t_sense < 1.0:
        return _result(sl, np.zeros((M, N), complex), S_sense.astype(complex), status='infeasible',
                       message=f'sensing thresholds unreachable with P_max: best min gain ratio {t_sense:.6g}',
                       sca_iterations=0, solve_time_s=time.perf_counter() - t_start,
                       min_gain_ratio=t_sense)
    pt = _point_from_warm(sl, warm_start, opts) if warm_start is not None else None
    msgs: list[str] = []
    if pt is None:
        if warm_start is not None:
            msgs.append('warm start infeasible here; feasible default start used')
        pt = _initial_point(sl, S_sense, t_sense)
    level = 0
    active = _active_users(sl, pt.V, pt.G, opts) if opts.drop_users else list(range(M))
    R_prev, _ = _true_rate(sl, pt.Xs, pt.G)
    hist, shist = [R_prev], []
    n_solves, t_sdp, e_prop, lam_min_all = 0, 0.0, 0.0, np.inf
    status, it = 'optimal', 0
    try:
        for it in range(1, opts.max_iterations + 1):
            pt_new, active_new, level, info = _sca_step(sl, pt, level, active, opts)
            n_solves += info.sdp_solves
            t_sdp += info.sdp_time
            msgs.extend(info.messages)
            e_prop = max(e_prop, abs(info.surrogate_rec - info.surrogate_sdp) / max(abs(info.surrogate_sdp), 1e-12))
            lam_min_all = min(lam_min_all, info.lam_min)
            R, _ = _true_rate(sl, pt_new.Xs, pt_new.G)
            shist.append(info.surrogate_sdp)
            hist.append(R)
            pt, active = pt_new, active_new
            if abs(R - R_prev) <= opts.rel_tol * max(abs(R), 1e-12):
                break
            R_prev = R
        else:
            msgs.append(f'SCA iteration cap {opts.max_iterations} reached')
    except SolverError as exc:
        status = 'error'
        msgs.append(str(exc))
    return _result(sl, pt.V, pt.G, status=status, message='; '.join(msgs) or 'converged',
                   sca_iterations=it, solve_time_s=time.perf_counter() - t_start,
                   sdp_solves=n_solves, sdp_time_s=t_sdp, history=hist if opts.record_history else [],
                   surrogate_history=shist if opts.record_history else [],
                   prop1_max_rel_error=e_prop, prop1_min_eig_gd=float(lam_min_all),
                   active_users=tuple(active))


def _solve_chunk(args: tuple) -> list[SlotResult]:
    """Worker: solve a contiguous chunk of slots, chaining warm starts inside the chunk."""
    scn, positions, warms, opts, chain = args
    out: list[SlotResult] = []
    prev: SlotResult | None = None
    for p, w in zip(positions, warms):
        ws = w if w is not None else (prev if chain and prev is not None and prev.ok else None)
        try:
            res = solve_slot(scn, p, warm_start=ws, options=opts)
        except Exception as exc:  # keep the schedule going; the slot reports the error
            sl = _slot(scn, p)
            M, N = sl.h.shape
            res = _result(sl, np.zeros((M, N), complex), np.zeros((N, N), complex), status='error',
                          message=f'{type(exc).__name__}: {exc}', sca_iterations=0, solve_time_s=0.0)
        out.append(res)
        prev = res
    return out


class SolveCancelled(RuntimeError):
    """``solve_schedule`` stopped because its ``should_stop`` said so (deadline, shutdown)."""


def solve_schedule(scn: Scenario, positions: np.ndarray, warm_starts: Sequence[Any] | None = None,
                   workers: int = 2, options: SolverOptions | None = None, chain_warm_starts: bool = True,
                   chunk_size: int = 6, should_stop: Any = None) -> list[SlotResult]:
    """Solve (P2.2n) for every slot position (P, 2) (the slots of (P2.2) decouple, Section III-A).

    Slots are cut into fixed contiguous chunks of ``chunk_size`` (independent of ``workers``, so the
    results do not depend on the worker count); inside a chunk each slot is warm-started from the
    previous slot's solution when ``chain_warm_starts`` and no explicit ``warm_starts[n]`` is given.
    Chunks run in ``workers`` processes (forkserver, else spawn); the output keeps the slot order.
    ``should_stop()`` (optional) is polled between chunks and every 0.5 s while workers run; when
    it returns true the workers are terminated and :class:`SolveCancelled` is raised, so the work
    of one call is bounded by its caller (a service deadline, a shutdown).
    """
    def check() -> None:
        if should_stop is not None and should_stop():
            raise SolveCancelled('solve cancelled')

    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    P = len(pos)
    opts = options or SolverOptions()
    warms = list(warm_starts) if warm_starts is not None else [None] * P
    if len(warms) != P:
        raise ValueError(f'warm_starts has {len(warms)} entries for {P} positions')
    chunk_size = max(1, int(chunk_size))
    jobs = [(scn, pos[i:i + chunk_size], warms[i:i + chunk_size], opts, chain_warm_starts)
            for i in range(0, P, chunk_size)]
    workers = max(1, min(int(workers), len(jobs)))
    if workers == 1:
        chunks = []
        for j in jobs:
            check()
            chunks.append(_solve_chunk(j))
    else:
        # not 'fork': a parent that already ran Clarabel/BLAS holds thread pools whose locks a forked
        # child inherits (measured: the workers hung).  forkserver forks from a clean server.
        method = 'forkserver' if 'forkserver' in mp.get_all_start_methods() else 'spawn'
        with mp.get_context(method).Pool(workers, initializer=_worker_init) as pool:   # exit terminates
            if should_stop is None:
                chunks = pool.map(_solve_chunk, jobs, chunksize=1)
            else:
                it = pool.imap(_solve_chunk, jobs, chunksize=1)
                chunks = []
                while len(chunks) < len(jobs):
                    check()
                    try:
                        chunks.append(it.next(timeout=0.5))
                    except mp.TimeoutError:
                        continue
    return [r for c in chunks for r in c]


def _worker_init() -> None:
    # one BLAS thread per worker: the workers already use the cores
    for var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ.setdefault(var, '1')
    try:
        from threadpoolctl import threadpool_limits  # optional
        threadpool_limits(1)
    except ImportError:
        pass
