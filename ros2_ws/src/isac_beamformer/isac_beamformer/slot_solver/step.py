"""One SCA step: the convex (P2.5)^(k) at a linearisation point, solved in a reduced basis that is
escalated on a full-space KKT violation, then Proposition 1 and the verification."""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from isac_common.scenario import Scenario

from .conic import _basis, _DirectSCA, _functionals, _sca_problem, _solve_conic, _unembed
from .feasibility import _design_sensing, _make_feasible
from .geometry import LN2, _clip_psd, _forms, _interference_point, _rank_one, _slot, _Slot, _surrogate
from .options import SolverError, SolverOptions
from .prop1 import _active_users, _own_matrices, _Point, _reconstruct
from .working_set import _bucket, _refine_working_set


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
