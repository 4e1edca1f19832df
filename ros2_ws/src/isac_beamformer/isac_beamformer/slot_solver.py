"""Per-slot ISAC beamforming: SCA + SDR of (P2.5)^(k) with Proposition 1 (paper Section III-A).

For one UAV position the slot problem (P2.2n) maximises sum_m rho_m R_m (11) over beams w_m and
the sensing covariance G_d subject to the power budget (24a)/(25a) and the received beam-pattern
gain thresholds (24b)/(25b), eq. (12).  With W_m = w_m w_m^H it becomes (P2.3); the SCA step
(P2.4)^(k) replaces -log2(I_m + sigma^2) by its linearisation (28) at the current point, with
E_m^(k) of (29); dropping the rank constraint gives the convex SDP (P2.5)^(k).  Proposition 1,
eqs. (30)-(32), turns its solution into rank-one beams with the same objective; every solve is
checked numerically (rank one, G_d PSD, objective equal, feasibility re-verified).

Slot-integrated problem (``solve_slot`` with a path (K, 2) of the slot's predicted positions, e.g.
the RK4 grid points of the slot; the beams are held over the slot):
- the objective is the slot average of the weighted sum rate, sum_q omega_q sum_m rho_m R_m(p_q),
  over ``objective_points`` quadrature points q of the path (trapezoid weights omega_q): every
  (q, m) pair is a "virtual user" with channel h_m(p_q) and weight omega_q rho_m that shares the
  covariance W_m of user m, so the SCA linearisation (28)-(29) is unchanged (one E_qm per pair);
- the gain constraints (12) are imposed at grid points in a working set of (point, target) pairs:
  after every conic solve the gains of S = sum W_m + G_d are checked at every point of the path and
  the most violated point of each violated target is added, then the step is re-solved, so the
  accepted step meets (12) at every grid point (linear in S: the problem stays convex);
- Proposition 1 with several points: the own-signal term of user m is tr(A_m W_m) with
  A_m = sum_q omega_q rho_m h_qm h_qm^H / E_qm (rank <= Q), and the other terms depend on S only.
  w~_m = W_m^(1/2) y_m with y_m the top unit eigenvector of W_m^(1/2) A_m W_m^(1/2) (for one point
  this is exactly (30)); G~_d = sum W_m + G_d - sum w~_m w~_m^H is PSD, S is unchanged (power and
  every gain constraint keep their values), and the objective changes by
  sum_m tr(A_m W_m) - lambda_max(W_m^(1/2) A_m W_m^(1/2)) >= 0: zero for one point (the paper's
  exactness, checked on every solve) and, for a slot, the measured rank-one loss reported in
  ``prop1_max_rel_error``.
- a single position (2,) is the paper's per-slot design (P2.2n) exactly (Q = K = 1).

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
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import cvxpy as cp
import numpy as np

from . import channel
from isac_common.accel import blas_threads
from isac_common.scenario import Scenario

LN2 = float(np.log(2.0))


class SolverError(RuntimeError):
    """Conic solver failure that retries could not repair."""


@dataclass(frozen=True)
class SolverOptions:
    """Tuning of :func:`solve_slot`; defaults are the ones tested on the paper scenario."""

    rel_tol: float = 1e-4             # stop when |R_k - R_{k-1}| <= rel_tol * |R_k| (true sum rate)
    max_iterations: int = 60          # SCA iterations cap
    solver: str = 'CLARABEL'          # 'CLARABEL' or 'SCS' (cross-check)
    backend: str = 'auto'             # Clarabel: 'direct' (its own API), 'cvxpy' (same problem, built once
                                      # per shape) or 'auto': cvxpy for one point (measured 5-25 % less CPU
                                      # once compiled), direct for slot paths (3x less: shapes vary there)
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
    objective_points: int = 5         # slot mode: quadrature points of the slot-average rate
    max_slot_iterations: int = 60     # slot mode: SCA iterations per call (the ascent is slow there;
                                      # a warm start, e.g. Algorithm 1's next outer iteration, resumes it)
    ws_max_rounds: int = 25           # slot mode: working-set refinements per conic step
    ws_tol: float = 1e-8              # slot mode: a grid gain below (1 - ws_tol) Theta_th is added
    ws_bind_tol: float = 1e-3         # slot mode: before each conic step, add each target's lowest grid point
                                      # if its gain ratio at the linearisation point is below 1 + ws_bind_tol
                                      # (0: off)
    ws_seed: str = 'far'              # slot mode: initial working set per target: its farthest grid
                                      # point ('far') or that and both path ends ('ends')
    repair_max: float = 1e-4          # slot mode: relative gain shortfall repaired by mixing in S*
    polish: bool = True               # slot mode: after SCA step ``polish_after`` and every later one,
                                      # ascend the rank-one beams to a stationary point of the slot rate
                                      # (L-BFGS on the power sphere, G_d fixed or 0, (12) re-checked at
                                      # every grid point); the next SCA step verifies the polished point
    polish_after: int = 1             # slot mode: first SCA step followed by a polish (the SDP steps
                                      # choose the users / the basin, the polish climbs it; measured at
                                      # -20 dBm: 1 saves SDPs where 2 waited, same rates)
    polish_maxiter: int = 600         # L-BFGS iterations per polish
    polish_min_ratio: float = 1.05    # polish only iterates whose smallest grid gain ratio (12) exceeds this
    polish_sensing: bool = True       # slot mode: where sensing binds (grid gain ratio < polish_min_ratio) or
                                      # the ascent breaks (12), polish with (12) imposed at every grid point
                                      # (SLSQP on the beams, :func:`_ascend_beams_sensing`) instead of declining
    polish_sensing_maxiter: int = 200 # SLSQP iterations of that polish
    polish_sensing_first: bool = True # ... also right after the cold start's beam-space first step (False: only
                                      # after the first SCA step, one more conic solve where sensing binds).
                                      # Measured on 12 bench slots at -20 / -15 dBm against polish_sensing=False:
                                      # CPU p95 0.40 / 1.56 s (False: 0.69 / 1.44 s); 5-point objective -0.58 % ..
                                      # +33 % per slot (False: 0 .. +0.43 %, the old path's stationary points)
    polish_first: bool = True         # slot mode, cold start: replace the first SDP step by its rank-one
                                      # beam-space counterpart (then polished; verified by the next step)
    guess_users: bool = True          # slot mode: PSD blocks of the first step for the users predicted by
                                      # :func:`_guess_users` (a speed choice only: KKT-checked)
    guess_share: float = 1e-3         # ... users with at least this share of the power there
    mix_first: bool = True            # slot mode, cold start: where the beam-space first step misses (12)
                                      # (sensing binds), mix the max-min covariance S* into it (enough for
                                      # the polish's polish_min_ratio, else for (12)) instead of starting
                                      # all-sensing (measured at -20 dBm: CPU median 0.86 -> 0.21 s)
    path_gain_margin: float = 2e-3    # slot mode: (12) is imposed as Theta_r >= (1 + margin) Theta_th at
                                      # the grid points (capped at the max-min level t* when 1 <= t* < 1 + margin),
                                      # so that it holds between them too: beams exactly binding at the 10 ms
                                      # grid points dipped 1.6e-5 (relative) below Theta_th between them on the
                                      # paper scenario at -15 dBm (1 ms check); the planner passes its gain_margin
    skip_move_m: float = 0.0          # slot mode, warm start a converged SlotResult of the same scenario (users,
                                      # targets, thresholds: :func:`scenario_key`) designed for a path of the same
                                      # length: when no grid point moved more than this [m] since, and the warm
                                      # beams still meet the power budget and (12) at the design level at every
                                      # grid point of the new path (re-checked here), they are returned without a
                                      # conic solve, with rates (11) and gains (12) recomputed at the new path
                                      # (``SlotResult.skipped``).  0: off (every slot is solved)
    warm_polish_move_m: float = 0.0   # slot mode, warm start as for ``skip_move_m`` (converged, same key, same
                                      # length) but moved up to this [m] since its design: no SCA (conic) step,
                                      # only the polish of the warm beams at the new path (the ascent of
                                      # :func:`_polish`, (12) imposed and re-checked at every grid point); the
                                      # result keeps the warm start's design path, so a later call beyond this
                                      # distance from the last SCA-verified path runs the full SCA.  0: off


@dataclass
class SlotResult:
    """Beamforming of one slot, in the paper's units (W, bit/s/Hz).

    ``w`` (M, N): row m is w_m; ``gd`` (N, N): G_d.  ``status``: 'optimal', 'infeasible' (thresholds
    unreachable with P_max: ``min_gain_ratio`` is then the largest achievable min_j Theta_r,j /
    Theta_j^th, attained at ``binding_target`` / ``binding_point``, and the beams are the max-min
    sensing covariance) or 'error'.  For a slot path (K positions): ``user_rates`` and
    ``weighted_sum_rate`` are the slot averages (trapezoid over the K points, uniform time grid),
    ``target_gains_w`` the smallest gain of each target over the path, ``min_gain_ratio`` the
    smallest Theta_r,j(p_k) / Theta_j^th over every point and target.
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
    # slot mode (several positions): ``position`` is the first one, rates and gains are over the path
    num_points: int = 1                # K positions of the slot the beams were designed for
    binding_point: int = -1            # index k of the point where min_gain_ratio is attained
    binding_target: int = -1           # index j of the target where min_gain_ratio is attained
    working_set_size: int = 0          # (point, target) gain constraints in the final conic problem
    working_set: tuple = ()            # those (k, j) pairs
    polish_steps: int = 0              # slot mode: accepted polishes of the rank-one beams
    converged: bool = False            # the SCA loop stopped at its rel_tol test or at a stationary point
                                       # (not at its iteration cap, not an error)
    design_path: Any = None            # (K, 2) path the beams were designed for (a skipped slot keeps its
                                       # design path: the skip tolerance bounds the move from there)
    scenario_key: str = ''             # :func:`scenario_key` of the scenario they were designed in
    skipped: bool = False              # returned by the skip test of ``SolverOptions.skip_move_m``

    @property
    def ok(self) -> bool:
        return self.status == 'optimal'


# ----------------------------------------------------------------------------------------------
# Scaled slot geometry
# ----------------------------------------------------------------------------------------------
@dataclass
class _Slot:
    """Scaled slot geometry.  One position: Q = K = 1.  A path: Q objective points, K grid points.

    Objective rows are "virtual users" v = q * M + m (channel h_m(p_q), weight omega_q rho_m);
    ``h`` (Q*M, N), ``mv`` (Q*M,) = m of each row.  Gain constraints: (K, J) pairs; ``ws`` is the
    working set of (k, j) pairs imposed in the conic problems (all J targets for one point)."""

    scn: Scenario
    pos: np.ndarray          # (2,) first position
    path: np.ndarray         # (K, 2)
    h: np.ndarray            # (Q*M, N) scaled user channels at the objective points
    mv: np.ndarray           # (Q*M,) user index of each row of h
    rhov: np.ndarray         # (Q*M,) omega_q rho_m
    a_all: np.ndarray        # (K, J, N) unit-norm target steering vectors
    c_all: np.ndarray        # (K, J) scaled thresholds
    grid_w: np.ndarray       # (K,) weights of the slot average over the grid (sum 1)
    rho: np.ndarray          # (M,)
    ws: list = field(default_factory=list)
    sense: Any = None        # (t*, S*) of the max-min sensing problem once computed

    @property
    def num_users(self) -> int:
        return len(self.rho)

    @property
    def a(self) -> np.ndarray:
        """(L, N) steering vectors of the working set."""
        k, j = self._ws_idx()
        return self.a_all[k, j]

    @property
    def c(self) -> np.ndarray:
        """(L,) scaled thresholds of the working set."""
        k, j = self._ws_idx()
        return self.c_all[k, j]

    def _ws_idx(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.ws:
            return np.zeros(0, int), np.zeros(0, int)
        arr = np.asarray(self.ws, dtype=int)
        return arr[:, 0], arr[:, 1]


def _trapezoid(t: np.ndarray) -> np.ndarray:
    """Normalised trapezoid weights on the (increasing) abscissae t; [1] for one point."""
    if len(t) == 1:
        return np.ones(1)
    dt = np.diff(t)
    w = np.zeros(len(t))
    w[:-1] += 0.5 * dt
    w[1:] += 0.5 * dt
    return w / w.sum()


def _slot(scn: Scenario, pos: np.ndarray, objective_points: int = 5, ws_seed: str = 'far') -> _Slot:
    """Scaled geometry of one position (2,) or of a slot path (K, 2) (uniform time grid)."""
    if ws_seed not in ('far', 'ends'):
        raise ValueError("ws_seed must be 'far' or 'ends'")
    path = np.asarray(pos, dtype=float)
    path = path.reshape(1, 2) if path.ndim == 1 else path.reshape(-1, 2)
    K = len(path)
    if K == 0 or not np.all(np.isfinite(path)):
        raise ValueError('positions must be finite and at least one')
    grid_w = _trapezoid(np.arange(K, dtype=float))
    qi = np.unique(np.round(np.linspace(0, K - 1, max(1, min(K, int(objective_points))))).astype(int))
    wq = _trapezoid(qi.astype(float))
    g = channel.channels(path[qi], scn)                           # (Q, M, N)
    Q, M, N = g.shape
    h = (g * np.sqrt(scn.p_max_w / scn.noise_power_w)).reshape(Q * M, N)
    rho = np.asarray(scn.user_weights, dtype=float)
    d, _ = channel.distances(path, scn.targets, scn.altitude)     # (K, J)
    a_all = channel.steering_vectors(path, scn.targets, scn) / np.sqrt(N)
    a_all = a_all.reshape(K, len(scn.targets), N)
    gain_scale = scn.p_max_w * N * d ** (-scn.path_loss_exponent)
    c_all = np.asarray(scn.gain_thresholds_w, float)[None, :] / gain_scale
    sl = _Slot(scn, path[0].copy(), path, h, np.tile(np.arange(M), Q), np.kron(wq, rho), a_all, c_all,
               grid_w, rho)
    if K == 1:
        sl.ws = [(0, j) for j in range(c_all.shape[1])]
    else:
        # seeds: each target where its threshold is the highest (farthest point: the lowest gain
        # ratio of the isotropic start and of the max-min start alike, up to the steering vector)
        # and, with ws_seed 'ends', also at both ends of the path; the refinement after every conic
        # solve adds whatever grid point is violated
        seeds = set()
        for j in range(c_all.shape[1]):
            if c_all[0, j] > 0:
                seeds.add((int(np.argmax(c_all[:, j])), j))
                if ws_seed == 'ends':
                    seeds.update({(0, j), (K - 1, j)})
        sl.ws = sorted(seeds)
    return sl


def _grid_ratios(sl: _Slot, S: np.ndarray) -> np.ndarray:
    """(K, J) a_kj^H S a_kj / c_kj at every grid point (inf where the threshold is 0)."""
    K, J, N = sl.a_all.shape
    g = _qf(sl.a_all.reshape(K * J, N), S).reshape(K, J)
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where(sl.c_all > 0, g / np.where(sl.c_all > 0, sl.c_all, 1.0), np.inf)


def _refine_working_set(sl: _Slot, S: np.ndarray, tol: float, level: float = 1.0) -> list:
    """Add, for every target whose gain falls below (1 - tol) level on the path, its most violated
    grid point (if not yet in the working set).  Returns the added pairs."""
    r = _grid_ratios(sl, S)
    have = set(sl.ws)
    added = []
    for j in range(r.shape[1]):
        k = int(np.argmin(r[:, j]))
        if r[k, j] < (1.0 - tol) * level and (k, j) not in have:
            added.append((k, j))
    sl.ws = sorted(have | set(added))
    return added


def _bucket(n: int) -> int:
    """Padded working-set size (a few problem shapes, each compiled once by cvxpy)."""
    b = 8
    while b < n:
        b *= 2
    return b


def _qf(v: np.ndarray, X: np.ndarray) -> np.ndarray:
    """v_k^H X v_k for rows v_k (K, N) and one X, or per-matrix X (K, N, N)."""
    if X.ndim == 2:
        return np.einsum('kn,nl,kl->k', v.conj(), X, v).real
    return np.einsum('kn,knl,kl->k', v.conj(), X, v).real


def _forms(sl: _Slot, Xs: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """own_v = h_v^H X_m(v) h_v and total_v = h_v^H (sum X + G) h_v (noise units), per objective row."""
    S = Xs.sum(axis=0) + G
    return _qf(sl.h, Xs[sl.mv]), _qf(sl.h, S)


def _true_rate(sl: _Slot, Xs: np.ndarray, G: np.ndarray) -> tuple[float, np.ndarray]:
    """Weighted sum rate (11) (averaged over the objective points) and per-user rates (scaled)."""
    own, tot = _forms(sl, Xs, G)
    r = (np.log1p(tot) - np.log1p(tot - own)) / LN2
    per_user = np.bincount(sl.mv, weights=r * sl.rhov / sl.rho[sl.mv], minlength=sl.num_users)
    return float(r @ sl.rhov), per_user


def _surrogate(sl: _Slot, Xs: np.ndarray, G: np.ndarray, E: np.ndarray) -> float:
    """sum_q omega_q sum_m rho_m R~_qm^(k) of eq. (28) with E^(k) of (29), in bit/s/Hz."""
    own, tot = _forms(sl, Xs, G)
    interf = tot - own + 1.0
    return float(sl.rhov @ (np.log(tot + 1.0) - np.log(E) - (interf - E) / E) / LN2)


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


class _DirectSCA:
    """(P2.5)^(k) in the same reduced, scaled, real-embedded form handed to Clarabel's own API
    (no modelling layer: cvxpy's per-shape compilation cost more than the solves on a slot path).

    Variables x = [svec Z_1, ..., svec Z_nb, t_1, ..., t_V] (svec: upper triangle by columns,
    off-diagonals times sqrt 2, Clarabel's PSD triangle convention); maximise
    sum_v rho_v t_v - lin . vec(sum Z) + sum_i Ho_i . vec(Z_i) s.t. tr(sum Z) <= 2,
    B_l . vec(sum Z) >= c_l, (t_v, 1, Hs_v . vec(sum Z) + e_v) in K_exp (t_v <= log(...)), Z_i PSD.
    """

    _maps: dict = {}

    @classmethod
    def svec_map(cls, n2: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(flat index i*n2+j of each svec entry, scale sqrt2 or 1, diagonal mask)."""
        if n2 not in cls._maps:
            ii, jj = [], []
            for j in range(n2):
                for i in range(j + 1):
                    ii.append(i)
                    jj.append(j)
            ii, jj = np.array(ii), np.array(jj)
            sc = np.where(ii == jj, 1.0, np.sqrt(2.0))
            cls._maps[n2] = (ii * n2 + jj, sc, ii == jj)
        return cls._maps[n2]

    @classmethod
    def solve(cls, n2: int, nb: int, rhov: np.ndarray, Hs: np.ndarray, Ho: np.ndarray, lin: np.ndarray,
              e: np.ndarray, B: np.ndarray, c: np.ndarray, attempt: int
              ) -> tuple[str, list, float, np.ndarray, float]:
        """Returns (status, [Z_i], power multiplier, sensing multipliers, optimal value).

        The dense rows (rates, gains, power) act on one auxiliary y = svec(sum Z_i) (zero-cone
        equality), not on every block: otherwise they couple all blocks and the KKT factor fills in."""
        import clarabel
        import scipy.sparse as sp
        flat, sc, diag = cls.svec_map(n2)
        ns = len(flat)
        V, L = len(rhov), len(c)
        to_s = lambda F: F[..., flat] * sc            # noqa: E731  functional -> svec coefficients
        Hs_s, B_s, lin_s, Ho_s = to_s(Hs), to_s(B), to_s(lin), to_s(Ho)
        # x = [svec Z_1 .. svec Z_nb, y, t]
        ny0 = nb * ns
        nt0 = ny0 + ns
        nx = nt0 + V
        q = np.concatenate([-Ho_s[:nb].ravel(), lin_s, -rhov])
        eq = sp.hstack([sp.hstack([sp.identity(ns)] * nb), -sp.identity(ns), sp.csc_matrix((ns, V))])
        dense = np.zeros((1 + L + 3 * V, ns))
        dense[0] = diag
        dense[1:1 + L] = -B_s
        dense[1 + L + 2::3][:V] = -Hs_s
        tcol = np.zeros((1 + L + 3 * V, V))
        tcol[1 + L + 3 * np.arange(V), np.arange(V)] = -1.0
        mid = sp.hstack([sp.csc_matrix((1 + L + 3 * V, ny0)), sp.csc_matrix(dense), sp.csc_matrix(tcol)])
        psd = sp.hstack([-sp.identity(ny0), sp.csc_matrix((ny0, ns + V))])
        A = sp.vstack([eq, mid, psd]).tocsc()
        bx = np.zeros(3 * V)
        bx[1::3] = 1.0
        bx[2::3] = e
        b = np.concatenate([np.zeros(ns), [2.0], -c, bx, np.zeros(ny0)])
        cones = ([clarabel.ZeroConeT(ns), clarabel.NonnegativeConeT(1 + L)] + [clarabel.ExponentialConeT()] * V
                 + [clarabel.PSDTriangleConeT(n2)] * nb)
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.max_threads = 1
        if attempt == 1:
            st.max_iter, st.static_regularization_constant = 400, 1e-7
        elif attempt >= 2:
            st.max_iter, st.equilibrate_enable = 400, False
        sol = clarabel.DefaultSolver(sp.csc_matrix((nx, nx)), q, A, b, cones, st).solve()
        status = str(sol.status)
        if status not in ('Solved', 'AlmostSolved'):
            return ('infeasible' if 'Infeasible' in status else status), [], 0.0, np.zeros(L), float('nan')
        x, z = np.asarray(sol.x), np.asarray(sol.z)
        Zs = []
        for i in range(nb):
            Z = np.zeros(n2 * n2)
            Z[flat] = x[i * ns:(i + 1) * ns] / sc
            Z = Z.reshape(n2, n2)
            Zs.append(Z + np.triu(Z, 1).T)
        return 'optimal', Zs, float(z[ns]), z[ns + 1:ns + 1 + L].copy(), -float(sol.obj_val)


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
    """Users whose SINR exceeds ``active_sinr_tol`` (at some objective point): they keep a PSD
    block in the next SDP.  Interior-point solutions leave every user a little power; a wrongly
    dropped user is put back by the KKT check, so this only decides the problem size, not the answer."""
    own, tot = _forms(sl, _rank_one(V), G)
    sinr = own / (tot - own + 1.0)
    on = set(int(m) for m in sl.mv[sinr > opts.active_sinr_tol])
    return [m for m in range(sl.num_users) if m in on]


def _reconstruct(sl: _Slot, Xs: np.ndarray, G: np.ndarray, opts: SolverOptions,
                 E: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, float]:
    """Proposition 1, eqs. (30)-(32).  Returns beams V (M, N), G~ (before clipping), lambda_min(G~).

    Switched-off users (h_m^H W_m h_m <= user_off_tol, the division in (30) is undefined): w~_m = 0
    and their whole W_m goes into G~ by (32); this changes the (28) objective by at most
    rho_m * user_off_tol / E_m, i.e. nothing at the solver's precision.
    """
    M, N = Xs.shape[0], Xs.shape[1]
    V = np.zeros((M, N), dtype=complex)
    single = len(sl.h) == M
    A = None if single else _own_matrices(sl, np.ones(len(sl.h)) if E is None else E)
    for m in range(M):
        if single:
            Xh = Xs[m] @ sl.h[m]
            q = float(np.real(sl.h[m].conj() @ Xh))
            if q > opts.user_off_tol:
                V[m] = Xh / np.sqrt(q)                              # (30)
            continue
        # several points: w~ = W^(1/2) y, y the top eigenvector of W^(1/2) A_m W^(1/2), W = L L^H:
        # the rank-one part of W_m that keeps most of the own term tr(A_m W_m) of (28)
        lamw, Qw = np.linalg.eigh(Xs[m])
        keep = lamw > 1e-14 * max(float(lamw[-1]), 1e-300)
        if not np.any(keep) or float(np.real(np.einsum('mn,nl,ml->', sl.h[sl.mv == m].conj(), Xs[m],
                                                          sl.h[sl.mv == m]))) <= opts.user_off_tol:
            continue
        Lw = Qw[:, keep] * np.sqrt(lamw[keep])
        T = Lw.conj().T @ A[m] @ Lw
        _, Y = np.linalg.eigh(0.5 * (T + T.conj().T))
        V[m] = Lw @ Y[:, -1]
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
    return p_slack, (_grid_ratios(sl, S) - 1.0).ravel()     # (12) at every grid point of the slot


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
    if not ok and p_slack >= -opts.feas_tol and len(sl.path) > 1 and float(np.min(s_slack)) > -opts.repair_max:
        # a slot path: interior-point tolerance can leave a grid gain a hair below its threshold.
        # Mix in the max-min sensing covariance S* (ratio t* >= 1 everywhere, tr 1): gains are
        # linear in S, so (1 - theta) S + theta S* meets (12) at every point for the theta below;
        # beams stay rank one (scaled by sqrt(1 - theta)), G_d stays PSD, power stays <= 1.
        if sl.sense is None:
            sl.sense = _max_min_ratio(sl, opts)
        t_s, S_s = sl.sense
        r = s_slack + 1.0
        if t_s > 1.0:
            theta = float(np.max(np.clip((1.0 - r) / (t_s - r), 0.0, None))) * (1.0 + 1e-6)
            if theta <= opts.repair_max * 10:
                V, G = V * np.sqrt(1.0 - theta), (1.0 - theta) * G + theta * np.asarray(S_s, complex)
                p_slack, s_slack = _feasibility(sl, _rank_one(V), G)
                ok = p_slack >= -opts.feas_tol and bool(np.all(s_slack >= -opts.feas_tol))
    return V, G, ok


# ----------------------------------------------------------------------------------------------
# Sensing feasibility and initial point
# ----------------------------------------------------------------------------------------------
def _max_min_ratio(sl: _Slot, opts: SolverOptions) -> tuple[float, np.ndarray]:
    """Largest t with a_j^H S a_j >= t c_j for all j under tr S <= 1 (scaled), and its S."""
    N = sl.h.shape[1]
    pos_all = sl.c_all > 0
    if not np.any(pos_all):
        return np.inf, np.eye(N) / N
    iso = np.eye(N) / N
    # isotropic covariance: a^H (I/N) a = 1/N for unit a, at every grid point
    t_iso = float(np.min(1.0 / N / sl.c_all[pos_all]))
    # the span of every steering vector of the path (tiny: they depend on the distance only)
    U = _basis(sl.a_all[pos_all], 1e-9, opts.seed)
    best_t, best_S = t_iso, iso
    for _round in range(opts.ws_max_rounds + 1):
        pos_j = sl.c > 0
        a, c = sl.a[pos_j], sl.c[pos_j]
        L = len(c)
        Lp = L if len(sl.path) == 1 else _bucket(L)
        pr = _maxmin_problem(U.shape[1], Lp)
        B = _functionals(a, U) / c[:, None]
        pr.B.value = B[np.arange(Lp) % L]          # padding repeats rows: the same constraints
        for attempt in range(opts.max_retries):
            st = _solve_conic(pr.prob, opts, attempt)
            if st == 'optimal':
                break
        else:
            return best_t, best_S   # the best certificate found (isotropic at worst)
        S = _clip_psd(_unembed(pr.Z.value, U))
        S = S / max(float(np.trace(S).real), 1e-300)
        r = _grid_ratios(sl, S)
        t = float(np.min(r))        # achieved on the whole grid: a valid certificate
        if t > best_t:
            best_t, best_S = t, S
        t_ws = float(pr.t.value) if pr.t.value is not None else t
        # the working-set optimum bounds the grid optimum from above: stop when they meet
        if len(sl.path) == 1 or t >= t_ws * (1.0 - opts.ws_tol) or not _refine_working_set(
                sl, S, opts.ws_tol, level=t_ws):
            break
    return best_t, best_S


def _initial_point(sl: _Slot, S_sense: np.ndarray, t_sense: float) -> _Point:
    """Documented feasible start: all of P_max in the sensing covariance G_d, no user beams.

    S_sense is isotropic (I/N) when that meets every threshold, else the max-min gain covariance;
    both have tr = P_max and meet the thresholds (t_sense >= 1).  Starting from here the SCA
    reached the better stationary points seen on the paper scenario (32.84 / 22.27), whereas a start
    with power on maximum-ratio beams to all users stalled in a worse one at (500, 420).
    """
    M, N = sl.num_users, sl.h.shape[1]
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
    if V.shape != (sl.num_users, sl.h.shape[1]) or G.shape != (sl.h.shape[1],) * 2 or not np.all(np.isfinite(V)):
        return None
    G = _clip_psd(0.5 * (G + G.conj().T))
    V, G, ok = _make_feasible(sl, V, G, opts)
    if not ok:
        return None
    return _Point(V, G)


def _mix_sensing(sl: _Slot, V: np.ndarray, opts: SolverOptions, target: float = 1.0
                 ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Beams V (whole budget, G_d = 0) made to meet (12) at every grid point with ratio ``target``
    (relative to the design level) by mixing in the max-min sensing covariance S* (``sl.sense``,
    grid ratios r_S >= t*, tr 1; needs t* > target): gains are linear in S, so sqrt(1 - theta) V with
    G_d = theta S* has ratios (1 - theta) r_V + theta r_S, >= target at every grid point for the
    smallest such theta; power stays 1, beams stay rank one, G_d PSD.  Returns (V, G_d, feasible)."""
    N = V.shape[1]
    if sl.sense is None:
        sl.sense = _max_min_ratio(sl, opts)
    t_s, S_s = sl.sense
    r = _grid_ratios(sl, _rank_one(V).sum(axis=0))
    short = r < target
    if not t_s > target or not np.any(short):
        return V, np.zeros((N, N), complex), False
    r_s = _grid_ratios(sl, np.asarray(S_s, complex))[short]
    theta = min(1.0, float(np.max((target - r[short]) / (r_s - r[short]))) * (1.0 + 1e-6))
    return _make_feasible(sl, V * np.sqrt(1.0 - theta), theta * np.asarray(S_s, complex), opts)


# ----------------------------------------------------------------------------------------------
# Polishing the rank-one beams (slot mode)
# ----------------------------------------------------------------------------------------------
def _rate_and_gradient(sl: _Slot, V: np.ndarray, q: np.ndarray, E: np.ndarray | None = None
                       ) -> tuple[float, np.ndarray]:
    """Slot-average weighted sum rate (11) of rank-one beams V (M, N) with the fixed extra
    interference q_v = h_v^H G h_v (scaled units, bit/s/Hz), and its real gradient written as a
    complex matrix (dR/dRe V + i dR/dIm V).  With ``E`` (E^(k) of (29)): the surrogate (28) instead,
    up to its constant.

    With a_vi = h_v^H v_i, tot_v = sum_i |a_vi|^2 + q_v + 1 and interf_v = tot_v - |a_v,m(v)|^2:
    R = sum_v rho_v (ln tot_v - ln interf_v) / ln 2 and dR/dv_i^* = sum_v c_vi a_vi h_v / ln 2 with
    c_vi = rho_v / tot_v - [i != m(v)] rho_v / interf_v (the real gradient is twice that); for (28)
    ln interf_v is replaced by its linearisation interf_v / E_v (c_vi: interf_v -> E_v)."""
    h, mv, rv = sl.h, sl.mv, sl.rhov
    A = h.conj() @ V.T                                  # (Q*M, M)
    P = np.abs(A) ** 2
    rows = np.arange(len(h))
    tot = P.sum(axis=1) + q + 1.0
    itf = tot - P[rows, mv]
    if E is None:
        R = float(rv @ (np.log(tot) - np.log(itf))) / LN2
        den = itf
    else:
        R = float(rv @ (np.log(tot) - itf / E)) / LN2
        den = E
    C = np.broadcast_to((rv / tot - rv / den)[:, None], P.shape).copy()
    C[rows, mv] = rv / tot
    return R, 2.0 * ((C * A).T @ h) / LN2


def _ascend_beams(sl: _Slot, V0: np.ndarray, G: np.ndarray, power: float, maxiter: int,
                  E: np.ndarray | None = None) -> np.ndarray:
    """Local maximiser of the slot rate (or, with ``E``, of the surrogate (28)) over rank-one beams
    with ||V||_F^2 = ``power`` and G fixed: L-BFGS on X with V = sqrt(power) X / ||X||_F (more power
    never lowers any SINR, nor (28), so the budget binds).  Beams that start at zero stay zero
    (their gradient is zero): the start picks the users."""
    from scipy.optimize import minimize
    M, N = V0.shape
    q = _qf(sl.h, G)
    s = np.sqrt(power)

    def f(x: np.ndarray) -> tuple[float, np.ndarray]:
        X = (x[:M * N] + 1j * x[M * N:]).reshape(M, N)
        n = float(np.linalg.norm(X))
        V = s * X / n
        R, g = _rate_and_gradient(sl, V, q, E)
        gX = s * (g - np.real(np.vdot(V, g)) / power * V) / n     # chain rule through X / ||X||
        return -R, -np.concatenate([gX.real.ravel(), gX.imag.ravel()])

    x0 = np.concatenate([V0.real.ravel(), V0.imag.ravel()])
    res = minimize(f, x0, jac=True, method='L-BFGS-B',
                   options=dict(maxiter=maxiter, gtol=1e-10, ftol=1e-15, maxcor=30))
    X = (res.x[:M * N] + 1j * res.x[M * N:]).reshape(M, N)
    return s * X / float(np.linalg.norm(X))


def _ascend_beams_sensing(sl: _Slot, V0: np.ndarray, G: np.ndarray, power: float, maxiter: int,
                          near: float = 1.05, rounds: int = 6) -> np.ndarray | None:
    """Local maximiser of the slot rate over rank-one beams with ||V||_F^2 = ``power``, G fixed,
    subject to (12) at every grid point of the slot: the polish where sensing binds.

    (12) at grid point k, target j reads sum_m |a_kj^H v_m|^2 + a_kj^H G a_kj >= c_kj (quadratic
    in V, not convex as a set), so this is a local method: SLSQP on the real coordinates of the
    beams that carry power in ``V0`` (zero beams have zero gradient in the rate and in every gain,
    as in :func:`_ascend_beams`), constraints scaled as ratios, ratio >= 1 + 1e-8.  Imposed: the
    grid pairs where a target's ratio has a local minimum along the path or is below ``near`` (at
    the start; SLSQP's cost grows with the constraint count); if any other pair ends violated, the
    violated pairs and the end point's local minima are added and SLSQP resumes there, at most
    ``rounds`` times.  Returns
    None if SLSQP fails; the caller re-checks (12) at every grid point and the rate, as for any
    polish (measured on the paper scenario's bench slots at -20 dBm: 20-110 SLSQP iterations,
    0.02-0.1 s, where the SCA ascent needed 8-20 conic solves)."""
    from scipy.optimize import minimize
    M, N = V0.shape
    rows = np.flatnonzero(np.sum(np.abs(V0) ** 2, axis=1) > 1e-12 * max(power, 1e-300))
    if len(rows) == 0 or power <= 0:
        return None
    pos = sl.c_all > 0
    a_all = sl.a_all[pos]                                # (L, N) every constrained grid pair
    c_all = sl.c_all[pos]
    base_all = _qf(a_all, G) / c_all                     # ratio contributed by G_d (fixed)
    q = _qf(sl.h, G)
    n = len(rows) * N

    def unpack(x: np.ndarray) -> np.ndarray:
        V = np.zeros((M, N), complex)
        V[rows] = (x[:n] + 1j * x[n:]).reshape(len(rows), N)
        return V

    def ratios(x: np.ndarray, sel: np.ndarray | slice = slice(None)) -> np.ndarray:
        P = a_all[sel].conj() @ unpack(x)[rows].T          # (L, m) a_l^H v_m
        return base_all[sel] + np.sum(np.abs(P) ** 2, axis=1) / c_all[sel]

    def f(x: np.ndarray) -> tuple[float, np.ndarray]:
        R, g = _rate_and_gradient(sl, unpack(x), q)
        g = g[rows]
        return -R, -np.concatenate([g.real.ravel(), g.imag.ravel()])

    def selected(r: np.ndarray, near: float = near) -> np.ndarray:
        # (12) binds, if anywhere, at a local minimum along the path of a target's gain ratio
        R2 = np.full(pos.shape, np.inf)
        R2[pos] = r
        lo = np.vstack([np.full((1, R2.shape[1]), np.inf), R2[:-1]])
        hi = np.vstack([R2[1:], np.full((1, R2.shape[1]), np.inf)])
        return ((R2 <= lo) & (R2 <= hi) & np.isfinite(R2))[pos] | (r < near)

    x = np.concatenate([V0[rows].real.ravel(), V0[rows].imag.ravel()])
    x *= np.sqrt(power) / max(float(np.linalg.norm(x)), 1e-300)
    sel = selected(ratios(x))
    for _ in range(rounds):
        idx = np.flatnonzero(sel)
        a, c = a_all[idx], c_all[idx]

        def gains_jac(x: np.ndarray, a: np.ndarray = a, c: np.ndarray = c) -> np.ndarray:
            P = a.conj() @ unpack(x)[rows].T
            Gc = 2.0 * P[:, :, None] * a[:, None, :] / c[:, None, None]    # d/dRe v + i d/dIm v
            return np.concatenate([Gc.real.reshape(len(c), -1), Gc.imag.reshape(len(c), -1)], axis=1)

        cons = [{'type': 'eq', 'fun': lambda x: np.array([x @ x - power]), 'jac': lambda x: 2.0 * x[None, :]},
                {'type': 'ineq', 'fun': lambda x, idx=idx: ratios(x, idx) - (1.0 + 1e-8), 'jac': gains_jac}]
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            res = minimize(f, x, jac=True, method='SLSQP', constraints=cons,
                           options=dict(maxiter=maxiter, ftol=1e-10))
        if not np.all(np.isfinite(res.x)):
            return None
        x = res.x
        r = ratios(x)
        viol = (r < 1.0) & ~sel
        if not np.any(viol):
            break
        sel |= viol | selected(r, 1.0)
    V = unpack(x)
    return V * np.sqrt(power) / max(float(np.linalg.norm(V)), 1e-300)


def _surrogate_beams(sl: _Slot, pt: _Point, opts: SolverOptions) -> np.ndarray:
    """Rank-one maximiser (G_d = 0, whole budget) of the surrogate (28) linearised at ``pt``, from
    maximum-ratio beams to every user (L-BFGS, :func:`_ascend_beams`): a cheap stand-in for the
    SDP step (P2.5)^(k) when sensing is slack."""
    M, N = sl.num_users, sl.h.shape[1]
    V0 = np.zeros((M, N), complex)
    np.add.at(V0, sl.mv, sl.h)
    V0 /= np.maximum(np.linalg.norm(V0, axis=1, keepdims=True), 1e-300)
    E = _interference_point(sl, pt.Xs, pt.G)
    return _ascend_beams(sl, V0 / np.sqrt(M), np.zeros((N, N), complex), 1.0, opts.polish_maxiter, E)


def _guess_users(sl: _Slot, pt: _Point, opts: SolverOptions) -> list[int]:
    """Users that get power in the next (P2.5)^(k) step, predicted cheaply: the rank-one maximiser
    of the surrogate (28) at ``pt`` (G_d = 0, whole budget) from maximum-ratio beams to every user.

    Only the size of the conic problem depends on this (users without a PSD block are KKT-checked
    and added, needless blocks get zero power): the accepted step is the same.  Measured on the
    paper scenario: the same users as the SDP step from the all-sensing start, in 10 ms instead of
    two extra conic solves."""
    share = np.sum(np.abs(_surrogate_beams(sl, pt, opts)) ** 2, axis=1)
    return [m for m in range(sl.num_users) if share[m] > opts.guess_share]


def _polish(sl: _Slot, pt: _Point, R: float, opts: SolverOptions) -> tuple[_Point, float] | None:
    """Polished point of a slot SCA iterate, or None if no candidate raises the slot rate.

    Candidates: the beams ascended with G_d kept (power budget 1 - tr G_d), and with G_d = 0 and
    the whole budget; by L-BFGS without (12) where sensing is slack (grid ratio >= polish_min_ratio),
    and, with ``polish_sensing``, by SLSQP with (12) imposed where it binds or where no unconstrained
    candidate kept (12) (:func:`_ascend_beams_sensing`).  A candidate is kept only if it meets the
    power budget and (12) at every grid point of the slot (checked, after the same repair as any
    SCA iterate: see :func:`_make_feasible`) and its slot rate exceeds ``R``."""
    if not np.any(np.abs(pt.V) > 0):
        return None
    binding = float(np.min(_grid_ratios(sl, pt.Xs.sum(axis=0) + pt.G))) < opts.polish_min_ratio
    if binding and not opts.polish_sensing:
        return None     # sensing (nearly) binds: beams ascended without (12) would violate it
    best = None
    trG = float(np.trace(pt.G).real)
    cands = [(pt.G, 1.0 - trG)] + ([(np.zeros_like(pt.G), 1.0)] if np.any(np.abs(pt.G) > 0) else [])
    # unconstrained ascent where sensing is slack; where it binds, or where no such candidate kept
    # (12), the ascent with (12) imposed at every grid point (slower: SLSQP)
    for sensing in ((False, True) if not binding else (True,)):
        if sensing and (best is not None or not opts.polish_sensing):
            break
        for G, power in cands:
            if power <= 1e-9:
                continue
            if sensing:
                V = _ascend_beams_sensing(sl, pt.V, G, power, opts.polish_sensing_maxiter)
                if V is None:
                    continue
            else:
                V = _ascend_beams(sl, pt.V, G, power, opts.polish_maxiter)
            V, Gc, ok = _make_feasible(sl, V, np.asarray(G, complex), opts)
            if not ok:
                continue
            Rc, _ = _true_rate(sl, _rank_one(V), Gc)
            if Rc > R and (best is None or Rc > best[1]):
                best = (_Point(V, Gc), Rc)
    return best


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
    # the accepted (P2.5)^(k) solution before Proposition 1 (scaled units) and the solver's optimum
    Xs: np.ndarray | None = None
    G: np.ndarray | None = None
    solver_value: float = float('nan')   # conic optimum converted to (28), bit/s/Hz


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
    coef = sl.rhov / E * (1.0 / (s + 1.0 / E) - 1.0)     # d f / d(h_v^H S h_v)
    hh = sl.h[:, :, None] * sl.h[:, None, :].conj()
    grad_G = np.einsum('m,mnl->nl', coef, hh)
    aa = sl.a[:, :, None] * sl.a[:, None, :].conj()
    N = sl.h.shape[1]
    ZG = lam * np.eye(N) - np.einsum('j,jnl->nl', mu, aa) - grad_G
    ZG = 0.5 * (ZG + ZG.conj().T)
    lamZ, Q = np.linalg.eigh(ZG)
    A = _own_matrices(sl, E)                              # (M, N, N): tr(A_m W_m) is m's own term
    trA = np.einsum('mnn->m', A).real
    scale = max(abs(lam), float(np.max(trA)) * 1e-3, 1e-12)
    basis_bad = lamZ[0] < -opts.kkt_tol * scale * 10
    viol = []
    for m in range(sl.num_users):
        if m in active:
            continue
        Zm = ZG - A[m]
        lm = float(np.linalg.eigvalsh(0.5 * (Zm + Zm.conj().T))[0])
        ref = max(scale, float(trA[m]))
        if lm < -opts.kkt_tol * ref:
            viol.append((lm / ref, m))
    return [m for _, m in sorted(viol)], bool(basis_bad)


def _own_matrices(sl: _Slot, E: np.ndarray) -> np.ndarray:
    """A_m = sum_q omega_q rho_m h_qm h_qm^H / E_qm (M, N, N): (P2.5)^(k) sees W_m only through
    tr(A_m W_m) and through S (rank one rho_m h_m h_m^H / E_m for one point)."""
    coef = sl.rhov / E
    M, N = sl.num_users, sl.h.shape[1]
    A = np.zeros((M, N, N), dtype=complex)
    np.add.at(A, sl.mv, coef[:, None, None] * sl.h[:, :, None] * sl.h[:, None, :].conj())
    return A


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
    M = sl.num_users
    msgs: list[str] = []
    n_solves, t_sdp, n_ws = 0, 0.0, 0
    if len(sl.path) > 1 and opts.ws_bind_tol > 0:
        # the linearisation point's (nearly) binding grid points join the working set before the
        # first solve: the step usually binds there too (a polished point binds at them exactly),
        # and each refinement round is a conic solve.  The accepted step is the same: it meets (12)
        # at every grid point whatever the working set it was solved with.
        _refine_working_set(sl, pt.Xs.sum(axis=0) + pt.G, -opts.ws_bind_tol)
    if opts.basis_tol <= 0:
        level = 2
    while True:
        act = sorted(active) if opts.drop_users else list(range(M))
        status = 'unsolved'
        for attempt in range(opts.max_retries):
            # attempt 1 re-mixes the basis (same span, different conditioning)
            U = _level_basis(sl, level, opts, opts.seed + (1 + n_solves if attempt else 0))
            L = len(sl.ws)
            Lp = L if len(sl.path) == 1 else _bucket(L)
            Fh = _functionals(sl.h, U)
            Fo = Fh * (sl.rhov / E)[:, None]
            # own term of user m: sum over its objective rows (tr(A_m W_m) in the embedding)
            Ho = (np.stack([Fo[sl.mv == m].sum(axis=0) for m in act]) if act else np.zeros((1, Fh.shape[1])))
            direct = opts.solver.upper() == 'CLARABEL' and (
                opts.backend == 'direct' or (opts.backend == 'auto' and len(sl.path) > 1))
            t0 = time.perf_counter()
            if direct:
                status, Zd, lam_d, mu_d, val_d = _DirectSCA.solve(
                    2 * U.shape[1], max(len(act), 1), sl.rhov, Fh / E[:, None], Ho, Fo.sum(axis=0),
                    1.0 / E, _functionals(sl.a, U), sl.c, attempt)
            else:
                pr = _sca_problem(U.shape[1], len(act), sl.rhov, Lp)
                pr.Hs.value = Fh / E[:, None]
                pr.Ho.value = Ho
                pr.lin.value = Fo.sum(axis=0)
                pr.e.value = 1.0 / E
                B = np.zeros((Lp, Fh.shape[1]))
                c = -np.ones(Lp)            # padding rows 0 >= -1: always slack, zero multiplier
                B[:L], c[:L] = _functionals(sl.a, U), sl.c
                pr.B.value = B
                pr.c.value = c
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
        if direct:
            Zv, lam, mu, conic_value = Zd, 2.0 * lam_d, mu_d, val_d
        else:
            Zv = [z.value for z in pr.Z]
            lam = 2.0 * float(pr.cons[0].dual_value)
            mu = np.asarray(pr.cons[1].dual_value, dtype=float).reshape(-1)[:len(sl.ws)]
            conic_value = float(pr.prob.value)
        Xs = np.zeros((M,) + (sl.h.shape[1],) * 2, dtype=complex)
        G = np.zeros(Xs.shape[1:], dtype=complex)
        for i, m in enumerate(act):
            Xs[m] = _unembed(Zv[i], U)
        if not act:
            G = _unembed(Zv[0], U)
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
        if len(sl.path) > 1:
            # (12) at every grid point of the slot: add the violated points, re-solve
            if n_ws < opts.ws_max_rounds and _refine_working_set(sl, Xs.sum(axis=0) + G, opts.ws_tol):
                n_ws += 1
                continue
        break
    sur_sdp = _surrogate(sl, Xs, G, E)
    # the conic objective is (28) in nats without the constant sum_q,m omega_q rho_m (1 - 1/E_qm)
    solver_value = (conic_value + float(sl.rhov @ (1.0 - 1.0 / E))) / LN2
    V, Gt, lam_min = _reconstruct(sl, Xs, G, opts, E)
    sur_rec = _surrogate(sl, _rank_one(V), Gt, E)
    if lam_min < -opts.psd_tol:
        raise SolverError(f'Proposition 1: G_d~ has eigenvalue {lam_min:.3e} P_max < -{opts.psd_tol:g} P_max')
    Gt = _clip_psd(Gt)
    V, Gt, ok = _make_feasible(sl, V, Gt, opts)
    if not ok:
        raise SolverError('reconstructed beams violate the power or sensing constraints')
    new_active = _active_users(sl, V, Gt, opts)
    info = _StepInfo(sur_sdp, sur_rec, lam_min, n_solves, t_sdp, msgs, Xs, G, solver_value)
    return _Point(V, Gt), new_active, level, info


# ----------------------------------------------------------------------------------------------
# Public API
# ----------------------------------------------------------------------------------------------
def _result(sl: _Slot, V: np.ndarray, G: np.ndarray, **kw: Any) -> SlotResult:
    """Rates (11) and gains (12) recomputed in watts at every point of the slot's path."""
    scn = sl.scn
    P = scn.p_max_w
    w, gd = V * np.sqrt(P), G * P
    K = len(sl.path)
    Wb = np.broadcast_to(w, (K,) + w.shape)
    Gb = np.broadcast_to(gd, (K,) + gd.shape)
    rates = sl.grid_w @ channel.user_rates(sl.path, Wb, Gb, scn)          # (M,) slot averages
    gains = channel.beam_pattern_gains(sl.path, Wb, Gb, scn)              # (K, J)
    th = np.asarray(scn.gain_thresholds_w, float)
    ratio, kb, jb = float('inf'), -1, -1
    if np.any(th > 0):
        r = np.where(th[None, :] > 0, gains / np.where(th > 0, th, 1.0)[None, :], np.inf)
        kb, jb = (int(i) for i in np.unravel_index(int(np.argmin(r)), r.shape))
        ratio = float(r[kb, jb])
    kw.setdefault('min_gain_ratio', ratio)
    kw.setdefault('binding_point', kb)
    kw.setdefault('binding_target', jb)
    return SlotResult(position=sl.pos.copy(), w=w, gd=gd, user_rates=rates,
                      weighted_sum_rate=float(rates @ scn.user_weights), target_gains_w=gains.min(axis=0),
                      gain_thresholds_w=np.array(th), power_w=float(np.sum(np.abs(w) ** 2) + np.trace(gd).real),
                      num_points=K, working_set_size=len(sl.ws), working_set=tuple(sl.ws),
                      design_path=sl.path.copy(), scenario_key=scenario_key(scn), **kw)


def _design_sensing(sl: _Slot, opts: SolverOptions) -> tuple[float, np.ndarray]:
    """Sensing feasibility first: (t*, S*) with t* the max-min gain ratio (12) over the design points
    (isotropic when that suffices), relative to the nominal thresholds; sets ``sl.sense``.

    Slot path with ``path_gain_margin`` m > 0: the design level of (12) becomes
    min(1 + m, t*) Theta_th at the grid points (``sl.c_all`` scaled, ``sl.sense`` relative to it), so
    that the gains also hold between the sampled points.  Reported ratios (:func:`_result`) stay
    relative to the nominal Theta_th."""
    N = sl.h.shape[1]
    pos_all = sl.c_all > 0
    if not np.any(pos_all):
        sl.sense = (np.inf, np.eye(N) / N)
        return sl.sense
    margin = opts.path_gain_margin if len(sl.path) > 1 else 0.0
    t_iso = float(np.min(1.0 / N / sl.c_all[pos_all]))
    if t_iso >= 1.0 + margin:
        t_sense, S_sense = t_iso, np.eye(N) / N
    else:
        t_sense, S_sense = _max_min_ratio(sl, opts)
    sl.sense = (t_sense, S_sense)
    if margin > 0 and t_sense >= 1.0:
        level = min(1.0 + margin, t_sense)
        sl.c_all = sl.c_all * level
        sl.sense = (t_sense / level, S_sense)
    return t_sense, S_sense


def unreachable_message(res: SlotResult) -> str:
    """One line naming the binding target, the point of the slot and by how much the sensing
    threshold is missed (from an 'infeasible' :class:`SlotResult`)."""
    from isac_common.units import ratio_db
    where = f' at point {res.binding_point} of {res.num_points}' if res.num_points > 1 else ''
    return (f'sensing threshold unreachable with P_max: target {res.binding_target}{where}, best '
            f'min gain ratio {res.min_gain_ratio:.6g} ({float(ratio_db(res.min_gain_ratio, 1.0)):+.2f} dB)')


def scenario_key(scn: Scenario) -> str:
    """Fingerprint of everything a slot's beams depend on besides the path: antennas, power, channel
    constants, users and their weights, targets and their thresholds.  A skip (``skip_move_m``) is
    allowed only between results of equal keys, so per-slot scenario copies with other users or
    targets never reuse each other's beams."""
    import hashlib
    hsh = hashlib.sha1()
    for v in (scn.num_antennas, scn.p_max_w, scn.beta0, scn.noise_power_w, scn.path_loss_exponent, scn.altitude):
        hsh.update(np.float64(v).tobytes())
    for a in (scn.users, scn.user_weights, scn.targets, scn.gain_thresholds_w):
        a = np.ascontiguousarray(a, dtype=float)
        hsh.update(np.asarray(a.shape, np.int64).tobytes())
        hsh.update(a.tobytes())
    return hsh.hexdigest()


def _skip(scn: Scenario, position: np.ndarray, warm: Any, opts: SolverOptions) -> SlotResult | None:
    """The warm result itself, re-evaluated at the new path, if ``skip_move_m`` allows it: a converged
    optimal :class:`SlotResult` of the same scenario key, designed for a path of the same length
    from which no grid point moved more than ``skip_move_m``, whose beams still meet the power budget
    and (12) at the design level (1 + ``path_gain_margin``) Theta_th at every grid point of the new
    path (to ``feas_tol``, as any accepted SCA iterate).  Else None (the slot is solved)."""
    if not (opts.skip_move_m > 0 and isinstance(warm, SlotResult) and warm.converged and warm.ok
            and warm.design_path is not None):
        return None
    path = np.asarray(position, dtype=float)
    path = path.reshape(1, 2) if path.ndim == 1 else path.reshape(-1, 2)
    old = np.asarray(warm.design_path, dtype=float)
    if old.shape != path.shape or not np.all(np.isfinite(path)):
        return None
    move = float(np.max(np.linalg.norm(path - old, axis=1)))
    if move > opts.skip_move_m or warm.scenario_key != scenario_key(scn):
        return None
    sl = _slot(scn, path, opts.objective_points, opts.ws_seed)
    P = scn.p_max_w
    V = np.asarray(warm.w, dtype=complex) / np.sqrt(P)
    G = np.asarray(warm.gd, dtype=complex) / P
    if V.shape != (sl.num_users, sl.h.shape[1]) or G.shape != (sl.h.shape[1],) * 2:
        return None
    level = 1.0 + (opts.path_gain_margin if len(path) > 1 else 0.0)
    S = _rank_one(V).sum(axis=0) + G
    if float(np.trace(S).real) > 1.0 + opts.feas_tol:
        return None
    if np.any(_grid_ratios(sl, S) < level * (1.0 - opts.feas_tol)):
        return None       # (12) would not hold at the design level somewhere on the new path
    res = _result(sl, V, G, status='optimal',
                  message=f'skipped: path moved {move:.3g} m <= skip_move_m {opts.skip_move_m:g} m since the '
                          'design; power and (12) re-checked at every grid point', sca_iterations=0,
                  solve_time_s=0.0, converged=True, skipped=True, active_users=warm.active_users)
    res.design_path = old.copy()
    return res


def _warm_move(scn: Scenario, position: np.ndarray, warm: Any) -> float:
    """Largest grid-point move [m] from a converged optimal warm :class:`SlotResult`'s design path
    (same scenario key, same path length); inf where that does not apply."""
    if not (isinstance(warm, SlotResult) and warm.converged and warm.ok and warm.design_path is not None):
        return float('inf')
    path = np.asarray(position, dtype=float)
    path = path.reshape(1, 2) if path.ndim == 1 else path.reshape(-1, 2)
    old = np.asarray(warm.design_path, dtype=float)
    if old.shape != path.shape or not np.all(np.isfinite(path)) or warm.scenario_key != scenario_key(scn):
        return float('inf')
    return float(np.max(np.linalg.norm(path - old, axis=1)))


def _warm_polish(sl: _Slot, warm: SlotResult, move: float, opts: SolverOptions) -> SlotResult | None:
    """``warm_polish_move_m``: the warm beams ascended at the new path by :func:`_polish` (no conic
    step), or None when the warm beams do not meet the power budget and (12) at the full design level
    (1 + ``path_gain_margin``) at every grid point of the new path (then the full SCA runs; ``sl`` is
    left as it was).  Measured on the paper scenario's slots moved 0.3-2 m at -40/-25 dBm: the same
    slot rate as the SCA from the same warm start to ~1e-9 relative (worst -2.6e-5), 5-15x less CPU."""
    P = sl.scn.p_max_w
    V = np.asarray(warm.w, dtype=complex) / np.sqrt(P)
    G = np.asarray(warm.gd, dtype=complex) / P
    if V.shape != (sl.num_users, sl.h.shape[1]) or G.shape != (sl.h.shape[1],) * 2 or not np.all(np.isfinite(V)):
        return None
    c_nominal = sl.c_all
    # beams meeting the full margin everywhere prove t* >= 1 + margin: the design level is
    # 1 + margin (as _design_sensing would set) without its max-min conic solve
    sl.c_all = c_nominal * (1.0 + opts.path_gain_margin)
    V, G, ok = _make_feasible(sl, V, _clip_psd(0.5 * (G + G.conj().T)), opts)
    if not ok:
        sl.c_all, sl.sense = c_nominal, None
        return None
    R0, _ = _true_rate(sl, _rank_one(V), G)
    pol = _polish(sl, _Point(V, G), R0, opts)
    pt = pol[0] if pol is not None else _Point(V, G)
    res = _result(sl, pt.V, pt.G, status='optimal',
                  message=f'warm polish only: path moved {move:.3g} m <= warm_polish_move_m '
                          f'{opts.warm_polish_move_m:g} m since the SCA design'
                          + ('' if pol is not None else '; warm beams kept (no ascent)'),
                  sca_iterations=0, solve_time_s=0.0, converged=True, polish_steps=int(pol is not None),
                  active_users=tuple(_active_users(sl, pt.V, pt.G, opts)))
    res.design_path = np.asarray(warm.design_path, dtype=float).copy()
    return res


def solve_slot(scn: Scenario, position: np.ndarray, warm_start: Any = None,
               options: SolverOptions | None = None) -> SlotResult:
    """Solve (P2.2n) by SCA over (P2.5)^(k) (eqs. (25)-(32)) at one UAV position (2,), or for a
    whole slot over its predicted path (K, 2) (uniform time grid, e.g. the RK4 grid points of the
    slot): slot-average rate objective and the gain constraints (12) at every point (see the
    module docstring).

    ``warm_start``: a :class:`SlotResult` or ``(w, gd)`` in watts (e.g. the neighbouring slot); used
    when feasible on the whole path, else the documented feasible start of :func:`_initial_point`.
    Never raises on infeasible thresholds or solver trouble: see ``status`` / ``message``
    (ValueError only for non-finite positions).
    """
    opts = options or SolverOptions()
    t_start = time.perf_counter()
    if warm_start is not None and opts.skip_move_m > 0:
        res = _skip(scn, position, warm_start, opts)
        if res is not None:
            res.solve_time_s = time.perf_counter() - t_start
            return res
    sl = _slot(scn, position, opts.objective_points, opts.ws_seed)
    M, N = sl.num_users, sl.h.shape[1]
    if warm_start is not None and len(sl.path) > 1 and opts.warm_polish_move_m > 0 and opts.polish:
        move = _warm_move(scn, position, warm_start)
        if move <= opts.warm_polish_move_m:
            res = _warm_polish(sl, warm_start, move, opts)
            if res is not None:
                res.solve_time_s = time.perf_counter() - t_start
                return res
    t_sense, S_sense = _design_sensing(sl, opts)
    if t_sense < 1.0:
        res = _result(sl, np.zeros((M, N), complex), S_sense.astype(complex), status='infeasible',
                      message='', sca_iterations=0, solve_time_s=0.0)
        res.message = unreachable_message(res)
        res.solve_time_s = time.perf_counter() - t_start
        return res
    pt = _point_from_warm(sl, warm_start, opts) if warm_start is not None else None
    msgs: list[str] = []
    if pt is None:
        if warm_start is not None:
            msgs.append('warm start infeasible here; feasible default start used')
        pt = _initial_point(sl, S_sense, t_sense)
    level = 0
    active = _active_users(sl, pt.V, pt.G, opts) if opts.drop_users else list(range(M))
    multi = len(sl.path) > 1
    R_prev, _ = _true_rate(sl, pt.Xs, pt.G)
    hist, shist = [R_prev], []
    n_polish = 0
    if multi and opts.polish and opts.polish_first and not np.any(np.abs(pt.V) > 0):
        # cold start (no beams): a beam-space first step (rank-one maximiser of (28) at the start,
        # then polished); kept only if it meets (12) everywhere and raises the rate.  The SCA steps
        # below then start from it, the first one verifying it.
        V1, G1, ok = _make_feasible(sl, _surrogate_beams(sl, pt, opts), np.zeros_like(pt.G), opts)
        if not ok and opts.mix_first:
            # enough S* for the polish to apply (it needs a grid gain ratio of polish_min_ratio),
            # else just enough for (12)
            V0 = V1
            V1, G1, ok = _mix_sensing(sl, V0, opts, target=opts.polish_min_ratio)
            if not ok:
                V1, G1, ok = _mix_sensing(sl, V0, opts)
        if ok:
            R1, _ = _true_rate(sl, _rank_one(V1), G1)
            pol = _polish(sl, _Point(V1, G1), R1,
                          opts if opts.polish_sensing_first else replace(opts, polish_sensing=False))
            cand = pol if pol is not None else (_Point(V1, G1), R1)
            if cand[1] > R_prev:
                pt, R_prev = cand
                hist.append(R_prev)
                n_polish += 1
                active = _active_users(sl, pt.V, pt.G, opts) if opts.drop_users else active
                msgs.append('beam-space first step')
    if multi and opts.drop_users and opts.guess_users and not active:
        active = _guess_users(sl, pt, opts)
    n_solves, t_sdp, e_prop, lam_min_all = 0, 0.0, 0.0, np.inf
    status, it, polished, converged = 'optimal', 0, n_polish > 0, False
    cap = min(opts.max_iterations, opts.max_slot_iterations) if multi else opts.max_iterations
    try:
        for it in range(1, cap + 1):
            pt_new, active_new, level, info = _sca_step(sl, pt, level, active, opts)
            n_solves += info.sdp_solves
            t_sdp += info.sdp_time
            msgs.extend(info.messages)
            e_prop = max(e_prop, abs(info.surrogate_rec - info.surrogate_sdp) / max(abs(info.surrogate_sdp), 1e-12))
            lam_min_all = min(lam_min_all, info.lam_min)
            R, _ = _true_rate(sl, pt_new.Xs, pt_new.G)
            shist.append(info.surrogate_sdp)
            if multi and R < R_prev:
                # the rank-one step of a slot is not exact (see Proposition 1 above): never go down
                msgs.append(f'SCA stopped: rank-one step would lower the slot rate ({R:.6g} < {R_prev:.6g})'
                            + ('; polished beams kept' if polished else ''))
                converged = True
                break
            polished = False
            hist.append(R)
            pt, active = pt_new, active_new
            if abs(R - R_prev) <= opts.rel_tol * max(abs(R), 1e-12):
                converged = True
                break
            R_prev = R
            if multi and opts.polish and it >= opts.polish_after and it < cap:
                pol = _polish(sl, pt, R, opts)
                if pol is not None:
                    # the next SCA step starts at the polished beams: it verifies them (no ascent
                    # left: stop there) or continues the ascent
                    pt, R_prev = pol
                    hist.append(R_prev)
                    active = _active_users(sl, pt.V, pt.G, opts) if opts.drop_users else active
                    n_polish += 1
                    polished = True
        else:
            msgs.append(f'SCA iteration cap {cap} reached')
    except SolverError as exc:
        status = 'error'
        msgs.append(str(exc))
    return _result(sl, pt.V, pt.G, status=status, message='; '.join(msgs) or 'converged',
                   sca_iterations=it, solve_time_s=time.perf_counter() - t_start,
                   sdp_solves=n_solves, sdp_time_s=t_sdp, history=hist if opts.record_history else [],
                   surrogate_history=shist if opts.record_history else [],
                   prop1_max_rel_error=e_prop, prop1_min_eig_gd=float(lam_min_all),
                   active_users=tuple(active), polish_steps=n_polish, converged=converged and status == 'optimal')


@dataclass
class StepResult:
    """One convex step (P2.5)^(k) at a given linearisation point, in the paper's units (W, bit/s/Hz).

    ``W_sdp`` (M, N, N), ``gd_sdp`` (N, N): the solver's optimum of (P2.5)^(k) (full space);
    ``solver_value``: the conic solver's optimal value converted to sum_m rho_m R~_m^(k) of (28);
    ``w`` (M, N), ``gd``: the Proposition 1 beams (30)-(32) after PSD clipping and the feasibility
    scaling that :func:`solve_slot` applies; ``surrogate_sdp`` / ``surrogate_rec``: (28) at the SDP
    solution / at the rank-one reconstruction; ``prop1_min_eig_gd``: lambda_min(G_d~) / P_max.
    """

    position: np.ndarray
    W_sdp: np.ndarray
    gd_sdp: np.ndarray
    w: np.ndarray
    gd: np.ndarray
    solver_value: float
    surrogate_sdp: float
    surrogate_rec: float
    prop1_min_eig_gd: float
    sdp_solves: int
    messages: list


def solve_sca_step(scn: Scenario, position: np.ndarray, w: np.ndarray, gd: np.ndarray,
                   options: SolverOptions | None = None) -> StepResult:
    """Solve the convex (P2.5)^(k) once, linearised (28)-(29) at the beams ``w`` (M, N) and sensing
    covariance ``gd`` (N, N) in watts, then apply Proposition 1 (30)-(32): the very step of every SCA
    iteration of :func:`solve_slot`.  ``position`` may be a slot path (K, 2): the slot-integrated
    step (working set refined until (12) holds at every point; rank-one extraction of the module
    docstring).  Raises :class:`SolverError` if the conic solve or the
    Proposition 1 verification fails, ValueError if the point has the wrong shape."""
    opts = options or SolverOptions()
    sl = _slot(scn, position, opts.objective_points, opts.ws_seed)
    P = scn.p_max_w
    V = np.asarray(w, dtype=complex) / np.sqrt(P)
    G0 = np.asarray(gd, dtype=complex) / P
    MN = (sl.num_users, sl.h.shape[1])
    if V.shape != MN or G0.shape != (MN[1],) * 2:
        raise ValueError(f'point has shapes {V.shape}, {G0.shape}; expected {MN} and {(MN[1],) * 2}')
    pt = _Point(V, G0)
    if len(sl.path) > 1:
        _design_sensing(sl, opts)      # the same design level of (12) as solve_slot's steps
    active = _active_users(sl, pt.V, pt.G, opts) if opts.drop_users else list(range(sl.num_users))
    new, _, _, info = _sca_step(sl, pt, 0, active, opts)
    return StepResult(position=sl.pos.copy(), W_sdp=info.Xs * P, gd_sdp=info.G * P,
                      w=new.V * np.sqrt(P), gd=new.G * P, solver_value=info.solver_value,
                      surrogate_sdp=info.surrogate_sdp, surrogate_rec=info.surrogate_rec,
                      prop1_min_eig_gd=info.lam_min, sdp_solves=info.sdp_solves, messages=info.messages)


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
            sl = _slot(scn, p, opts.objective_points, opts.ws_seed)
            M, N = sl.num_users, sl.h.shape[1]
            res = _result(sl, np.zeros((M, N), complex), np.zeros((N, N), complex), status='error',
                          message=f'{type(exc).__name__}: {exc}', sca_iterations=0, solve_time_s=0.0)
        out.append(res)
        prev = res
    return out


class SolveCancelled(RuntimeError):
    """``solve_schedule`` stopped because its ``should_stop`` said so (deadline, shutdown)."""


def _start_method() -> str:
    # not 'fork': a parent that already ran Clarabel/BLAS holds thread pools whose locks a forked
    # child inherits (measured: the workers hung).  forkserver forks from a clean server.
    return 'forkserver' if 'forkserver' in mp.get_all_start_methods() else 'spawn'


class SolverPool:
    """Worker processes for :func:`solve_schedule` kept across calls (a new pool costs ~3 s wall and
    ~1.5 s CPU of imports per worker before its first job: measured in docs/BENCHMARKS.md).

    Created lazily on the first parallel call, in this process (a copy inherited by a fork is not
    used: it is re-created there); :meth:`shutdown` closes it (workers joined, no process left) and
    a cancelled call terminates it (the next call starts a new one).  One caller at a time: the pool
    is not shared between concurrent solves (the beamformer node's concurrent requests keep their
    own per-call pools).  Results do not depend on it: the chunks are the same."""

    def __init__(self, workers: int = 2) -> None:
        self.workers = max(1, int(workers))
        self._pool: Any = None
        self._pid = -1
        self.starts = 0                  # pools started over this object's life

    def get(self) -> Any:
        """The live multiprocessing pool (started if needed)."""
        if self._pool is None or self._pid != os.getpid():
            self._pool = mp.get_context(_start_method()).Pool(self.workers, initializer=_worker_init)
            self._pid = os.getpid()
            self.starts += 1
        return self._pool

    @property
    def alive(self) -> bool:
        return self._pool is not None and self._pid == os.getpid()

    def pids(self) -> list[int]:
        """Process ids of the pool's current worker processes (empty when not started)."""
        if not self.alive:
            return []
        return [p.pid for p in self._pool._pool if p.pid is not None]

    def terminate(self) -> None:
        """Stop the workers now (a cancelled solve); the next call starts a new pool."""
        if self.alive:
            self._pool.terminate()
            self._pool.join()
        self._pool = None

    def shutdown(self) -> None:
        """Close the pool and wait for its workers to exit."""
        if self.alive:
            self._pool.close()
            self._pool.join()
        self._pool = None

    def __enter__(self) -> 'SolverPool':
        return self

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()


_SHARED_POOLS: dict = {}


def shared_pool(workers: int = 2) -> SolverPool:
    """The process-wide :class:`SolverPool` of ``workers`` workers (one per size; shut down at exit,
    or by :func:`shutdown_shared_pools`)."""
    workers = max(1, int(workers))
    if not _SHARED_POOLS:
        import atexit
        atexit.register(shutdown_shared_pools)
    if workers not in _SHARED_POOLS:
        _SHARED_POOLS[workers] = SolverPool(workers)
    return _SHARED_POOLS[workers]


def shutdown_shared_pools() -> None:
    """Shut every shared pool down (idempotent)."""
    for pool in list(_SHARED_POOLS.values()):
        pool.shutdown()


def solve_schedule(scn: Scenario, positions: np.ndarray, warm_starts: Sequence[Any] | None = None,
                   workers: int = 2, options: SolverOptions | None = None, chain_warm_starts: bool = True,
                   chunk_size: int = 6, should_stop: Any = None, pool: SolverPool | None = None,
                   stats: dict | None = None) -> list[SlotResult]:
    """Solve (P2.2n) for every slot: one position per slot (P, 2), or a path per slot (P, K, 2)
    (slot-integrated, see :func:`solve_slot`); the slots of (P2.2) decouple (Section III-A).

    Slots are cut into fixed contiguous chunks of ``chunk_size`` (independent of ``workers``, so the
    results do not depend on the worker count); inside a chunk each slot is warm-started from the
    previous slot's solution when ``chain_warm_starts`` and no explicit ``warm_starts[n]`` is given.
    Chunks run in ``workers`` processes (forkserver, else spawn): a new pool for this call, or
    ``pool`` (a :class:`SolverPool` kept across calls; its own worker count), the output keeps the
    slot order.  ``should_stop()`` (optional) is polled between chunks and every 0.5 s while
    workers run; when it returns true the workers are terminated and :class:`SolveCancelled` is
    raised, so the work of one call is bounded by its caller (a service deadline, a shutdown).
    ``stats`` (optional dict) receives the call's figures: wall time, whether a pool was started,
    slots solved / skipped, conic solves, polishes, SCA iterations, the workers' solve seconds and
    the pickled size of the jobs (what goes to the workers).
    """
    def check() -> None:
        if should_stop is not None and should_stop():
            raise SolveCancelled('solve cancelled')

    t_call = time.perf_counter()
    pos = np.asarray(positions, dtype=float)
    pos = pos.reshape(-1, 2) if pos.ndim <= 2 else pos.reshape(pos.shape[0], -1, 2)
    P = len(pos)
    opts = options or SolverOptions()
    warms = list(warm_starts) if warm_starts is not None else [None] * P
    if len(warms) != P:
        raise ValueError(f'warm_starts has {len(warms)} entries for {P} positions')
    chunk_size = max(1, int(chunk_size))
    jobs = [(scn, pos[i:i + chunk_size], warms[i:i + chunk_size], opts, chain_warm_starts)
            for i in range(0, P, chunk_size)]
    n_workers = pool.workers if pool is not None else int(workers)
    n_workers = max(1, min(n_workers, len(jobs)))
    started = False
    if n_workers == 1:
        chunks = []
        for j in jobs:
            check()
            chunks.append(_solve_chunk(j))
    else:
        own = pool is None
        holder = SolverPool(n_workers) if own else pool
        started = not holder.alive
        try:
            mpool = holder.get()
            if should_stop is None:
                chunks = mpool.map(_solve_chunk, jobs, chunksize=1)
            else:
                it = mpool.imap(_solve_chunk, jobs, chunksize=1)
                chunks = []
                while len(chunks) < len(jobs):
                    check()
                    try:
                        chunks.append(it.next(timeout=0.5))
                    except mp.TimeoutError:
                        continue
        except BaseException:
            holder.terminate()        # a cancelled or failed call leaves no worker running
            raise
        if own:
            holder.terminate()        # as the former ``with Pool(...)``: its exit terminates
    out = [r for c in chunks for r in c]
    if stats is not None:
        import pickle
        stats.update(wall_s=time.perf_counter() - t_call, pool_started=started, workers=n_workers,
                     slots=P, skipped=sum(r.skipped for r in out), converged=sum(r.converged for r in out),
                     sdp_solves=sum(r.sdp_solves for r in out), polish_steps=sum(r.polish_steps for r in out),
                     sca_iterations=sum(r.sca_iterations for r in out),
                     solve_s=sum(r.solve_time_s for r in out), sdp_s=sum(r.sdp_time_s for r in out),
                     job_bytes=len(pickle.dumps(jobs)) if n_workers > 1 else 0)
    return out


def _worker_init() -> None:
    # One BLAS thread per worker: the workers already use the cores.  numpy (and its OpenBLAS)
    # is loaded before this initializer runs, so the environment variables only reach libraries
    # loaded later; the loaded OpenBLAS is set directly, for the worker's whole life.
    for var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ.setdefault(var, '1')
    blas_threads(1).__enter__()
