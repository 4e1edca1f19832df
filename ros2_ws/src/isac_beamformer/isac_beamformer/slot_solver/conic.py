"""The conic problems of the slot solver: the reduced basis and real embedding (module docstring of
:mod:`isac_beamformer.slot_solver`), (P2.5)^(k) and the max-min sensing problem, built once per
shape (DPP) and re-solved, or handed to Clarabel's own API."""
from __future__ import annotations

import warnings
from typing import Any

import cvxpy as cp
import numpy as np

from .options import SolverOptions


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
