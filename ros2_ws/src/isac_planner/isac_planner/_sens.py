"""Discrete adjoint and forward sensitivities over the per-step RK4 Jacobians (Appendix C, eq. (61)).

For the discrete system x_{k+1} = Phi(x_k, vartheta^{n(k)}) with A_k = dPhi/dx_k, B_k = dPhi/dvartheta
(from ``uav_dynamics_sim.integrate.rollout_with_sensitivities``) and a cost J = sum_k c_k(x_k):

- adjoint: lambda_N = dc_N/dx_N, lambda_k = dc_k/dx_k + A_k^T lambda_{k+1},
  dJ/dvartheta^n = sum_{k in slot n} B_k^T lambda_{k+1}  (exact gradient of the discretised J);
- forward: S_0 = 0, S_{k+1} = A_k S_k + B_k E_{n(k)}  (the discrete form of the auxiliary system (61)),
  used for the Jacobians of the explicit path constraints of the polishing step.

numba kernels when numba is available, numpy loops otherwise (same numbers).
"""
from __future__ import annotations

import numpy as np

from isac_common.accel import AVAILABLE as HAVE_NUMBA, njit

_jit = njit(cache=True, nogil=True)


@_jit
def _adjoint_kernel(A, B, slot, gx, n_slots):
    N = A.shape[0]
    nx = A.shape[1]
    nu = B.shape[2]
    lam = gx[N].copy()
    new = np.empty(nx)
    g = np.zeros((n_slots, nu))
    for k in range(N - 1, -1, -1):
        s = slot[k]
        for c in range(nu):
            acc = 0.0
            for r in range(nx):
                acc += B[k, r, c] * lam[r]
            g[s, c] += acc
        for c in range(nx):
            acc = gx[k, c]
            for r in range(nx):
                acc += A[k, r, c] * lam[r]
            new[c] = acc
        for c in range(nx):
            lam[c] = new[c]
    return g


@_jit
def _forward_kernel(A, B, slot, n_slots, nrows):
    N = A.shape[0]
    nx = A.shape[1]
    nu = B.shape[2]
    S = np.zeros((nx, n_slots * nu))
    Sn = np.zeros((nx, n_slots * nu))
    out = np.zeros((N + 1, nrows, n_slots * nu))
    for k in range(N):
        s = slot[k]
        ncol = (s + 1) * nu          # later slots have not acted yet: their columns are zero
        for r in range(nx):
            for c in range(ncol):
                acc = 0.0
                for q in range(nx):
                    a = A[k, r, q]
                    if a != 0.0:
                        acc += a * S[q, c]
                Sn[r, c] = acc
            for c in range(nu):
                Sn[r, s * nu + c] += B[k, r, c]
        for r in range(nx):
            for c in range(ncol):
                S[r, c] = Sn[r, c]
        for r in range(nrows):
            for c in range(ncol):
                out[k + 1, r, c] = S[r, c]
    return out


def adjoint_gradient(A: np.ndarray, B: np.ndarray, slot_of_step: np.ndarray, gx: np.ndarray,
                     n_slots: int) -> np.ndarray:
    """dJ/dvartheta (P, nu) for J = sum_k c_k(x_k) with explicit gradients ``gx`` (N+1, nx)."""
    return _adjoint_kernel(np.ascontiguousarray(A), np.ascontiguousarray(B),
                           np.ascontiguousarray(slot_of_step, dtype=np.int64),
                           np.ascontiguousarray(gx, dtype=np.float64), int(n_slots))


def forward_sensitivities(A: np.ndarray, B: np.ndarray, slot_of_step: np.ndarray, n_slots: int,
                          nrows: int = 4) -> np.ndarray:
    """dx_k[:nrows]/dvartheta for every grid point k: (N+1, nrows, P*nu), vartheta flattened slot-major."""
    return _forward_kernel(np.ascontiguousarray(A), np.ascontiguousarray(B),
                           np.ascontiguousarray(slot_of_step, dtype=np.int64), int(n_slots), int(nrows))
