"""Proposition 1, eqs. (30)-(32): rank-one beams from a (P2.5)^(k) solution, the scaled iterate
(:class:`_Point`) and the users that keep a PSD block."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import _forms, _rank_one, _Slot
from .options import SolverOptions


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


def _own_matrices(sl: _Slot, E: np.ndarray) -> np.ndarray:
    """A_m = sum_q omega_q rho_m h_qm h_qm^H / E_qm (M, N, N): (P2.5)^(k) sees W_m only through
    tr(A_m W_m) and through S (rank one rho_m h_m h_m^H / E_m for one point)."""
    coef = sl.rhov / E
    M, N = sl.num_users, sl.h.shape[1]
    A = np.zeros((M, N, N), dtype=complex)
    np.add.at(A, sl.mv, coef[:, None, None] * sl.h[:, :, None] * sl.h[:, None, :].conj())
    return A
