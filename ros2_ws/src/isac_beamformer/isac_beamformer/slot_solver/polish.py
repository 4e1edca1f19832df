"""Polishing the rank-one beams (slot mode): ascents of the slot rate (11) or of the surrogate (28)
over the beams, without (12) (L-BFGS) or with (12) at every grid point (SLSQP)."""
from __future__ import annotations

import warnings

import numpy as np

from .feasibility import _make_feasible
from .geometry import LN2, _grid_ratios, _interference_point, _qf, _rank_one, _Slot, _true_rate
from .options import SolverOptions
from .prop1 import _Point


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
