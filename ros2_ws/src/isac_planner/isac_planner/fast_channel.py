"""Compiled evaluation of the user rates (paper eq. (11)) and received beam-pattern gains (eq. (12))
with their exact (x, y) gradients, for a beam schedule that is held per slot.

The model is :mod:`isac_beamformer.channel` (the reference; ``test_fast_channel`` checks this module
against it, values and gradients, to 1e-10 relative).  This module only reorganises the arithmetic:

* steering vector (5)-(6) of the vertical half-wavelength ULA: b_n = x^n with x = exp(i*pi*z_u/d),
  computed as powers of one complex exponential instead of N exponentials;
* quadratic forms b^H S b with a fixed N x N matrix S are trigonometric polynomials of
  theta = pi*z_u/d:  Re(b^H S b) = Re(sum_{k>=0} h_k x^k), h_0 = tr S,
  h_k = sum_n S[n, n+k] + conj(sum_n S[n+k, n]).  The h_k are computed once per slot (per beam
  schedule), so g_m^H G_d g_m (the sensing part of the interference in (10)) and the transmit gain
  b_j^H (sum_m w_m w_m^H + G_d) b_j (below (11)) cost N instead of N^2 operations per point;
* the communication inner products g_m^H w_i of (10) (and their d/dd) are evaluated per point
  directly from the powers, as in the reference, so |g_m^H w_i|^2 keeps its accuracy for
  nearly-orthogonal (zero-forcing) beams.

Everything depends on the UAV position only through the distances d(p, q), with
d(d)/d(x, y) = (p - q) / d.  ``G_d`` is a covariance (Hermitian): the gradient formulas, like the
reference's 2 Re(dg^H G_d g), are the exact derivatives for Hermitian G_d.

If numba is not installed (or ``ISAC_DISABLE_NUMBA`` is set), :class:`SlotChannel` falls
back to :mod:`isac_beamformer.channel` on repeated beams; the numbers agree to rounding.
"""
from __future__ import annotations

import math

import numpy as np

from isac_beamformer import channel
from isac_common.scenario import Scenario

from isac_common.accel import AVAILABLE, jit_cached, numba

__all__ = ['AVAILABLE', 'SlotChannel', 'toeplitz_coefficients']

LN2 = math.log(2.0)


def toeplitz_coefficients(S: np.ndarray) -> np.ndarray:
    """h (..., N) with Re(b^H S b) = Re(sum_k h_k x^k) for b_n = x^n, |x| = 1 (any square S).

    h_0 = tr S, h_k = sum_n S[n, n+k] + conj(sum_n S[n+k, n]) for k >= 1.
    """
    S = np.asarray(S, dtype=complex)
    n = S.shape[-1]
    h = np.empty(S.shape[:-2] + (n,), dtype=complex)
    h[..., 0] = np.trace(S, axis1=-2, axis2=-1)
    for k in range(1, n):
        h[..., k] = (np.trace(S, offset=k, axis1=-2, axis2=-1)
                     + np.trace(S, offset=-k, axis1=-2, axis2=-1).conj())
    return h


def _rates_kernel(pos, slot, users, W, hq, z, a, sqrtb0, noise, rates, grad):  # pragma: no cover - jitted
    """Eqs. (4)-(11): rates[k, m] = R_m and grad[k, m, :] = dR_m/d(x, y) at pos[k] with slot slot[k]'s beams.

    g_m = sqrt(beta0) d^(-a/2) b(d), A_mi = g_m^H w_i, T_m = sum_i |A_mi|^2 + g_m^H G_d g_m,
    R_m = log2(T_m - |A_mm|^2 + sigma^2 + |A_mm|^2) - log2(T_m - |A_mm|^2 + sigma^2).
    """
    K = pos.shape[0]
    M = users.shape[0]
    N = W.shape[2]
    pw = np.empty(N, dtype=np.complex128)      # conj(x)^n: conj(b_n)
    A = np.empty(M, dtype=np.complex128)
    dA = np.empty(M, dtype=np.complex128)
    for k in range(K):
        s = slot[k]
        for m in range(M):
            dx = pos[k, 0] - users[m, 0]
            dy = pos[k, 1] - users[m, 1]
            d = math.sqrt(dx * dx + dy * dy + z * z)
            th = math.pi * (z / d)
            y = complex(math.cos(th), -math.sin(th))
            pw[0] = 1.0
            for n in range(1, N):
                pw[n] = pw[n - 1] * y
            amp = sqrtb0 * d ** (-0.5 * a)
            c1 = -0.5 * a / d                  # d/dd log amp
            c2 = math.pi * z / (d * d)         # conj(db_n/dd) = conj(b_n) * (i n c2)
            tot = 0.0
            dtot = 0.0
            for i in range(M):
                acc = 0j
                accn = 0j
                for n in range(N):
                    t = pw[n] * W[s, i, n]
                    acc += t
                    accn += n * t
                a_i = amp * acc
                da_i = amp * (c1 * acc + 1j * c2 * accn)
                A[i] = a_i
                dA[i] = da_i
                tot += a_i.real * a_i.real + a_i.imag * a_i.imag
                dtot += 2.0 * (a_i.real * da_i.real + a_i.imag * da_i.imag)
            # sensing interference g^H G_d g = amp^2 Re(sum_k h_k x^k)
            hs = 0j
            hsn = 0j
            for n in range(N):
                t = hq[s, n] * pw[n].conjugate()
                hs += t
                hsn += n * t
            a2 = amp * amp
            q = a2 * hs.real
            # d/dd: (a2)' = 2 c1 a2, d(x^n)/dd = x^n * (-i n c2)
            dq = 2.0 * c1 * q + a2 * c2 * hsn.imag
            total = tot + q
            dtotal = dtot + dq
            own = A[m].real * A[m].real + A[m].imag * A[m].imag
            down = 2.0 * (A[m].real * dA[m].real + A[m].imag * dA[m].imag)
            interf = total - own + noise
            rates[k, m] = math.log2(interf + own) - math.log2(interf)
            dr = (dtotal / (total + noise) - (dtotal - down) / (total - own + noise)) / LN2
            grad[k, m, 0] = dr * (dx / d)
            grad[k, m, 1] = dr * (dy / d)


def _gains_kernel(pos, slot, targets, hs, z, a, gains, grad):  # pragma: no cover - jitted
    """Eq. (12): gains[k, j] = Theta_r,j = b_j^H S b_j / d_j^a (S = sum_m w_m w_m^H + G_d of slot
    slot[k], through its Toeplitz coefficients ``hs``) and grad[k, j, :] = dTheta_r,j/d(x, y)."""
    K = pos.shape[0]
    J = targets.shape[0]
    N = hs.shape[1]
    for k in range(K):
        s = slot[k]
        for j in range(J):
            dx = pos[k, 0] - targets[j, 0]
            dy = pos[k, 1] - targets[j, 1]
            d = math.sqrt(dx * dx + dy * dy + z * z)
            th = math.pi * (z / d)
            x = complex(math.cos(th), math.sin(th))
            xn = 1.0 + 0j
            acc = 0j
            accn = 0j
            for n in range(N):
                t = hs[s, n] * xn
                acc += t
                accn += n * t
                xn = xn * x
            tg = acc.real
            # d(x^n)/dd = x^n * (-i n pi z / d^2): Re(-i t) = Im(t)
            dtg = (math.pi * z / (d * d)) * accn.imag
            da = d ** (-a)
            gains[k, j] = tg * da
            dg = dtg * da - a * tg * da / d
            grad[k, j, 0] = dg * (dx / d)
            grad[k, j, 1] = dg * (dy / d)


if AVAILABLE:
    _jit = jit_cached

    _rates_jit = _jit(_rates_kernel)
    _gains_jit = _jit(_gains_kernel)


class SlotChannel:
    """Rates (11) and received gains (12) with exact (x, y) gradients for a per-slot beam schedule.

    ``W`` (P, M, N) and ``Gd`` (P, N, N) are the slots' beams; every evaluation takes positions
    ``pos`` (K, 2) and ``slot`` (K,) (the slot whose beams are used at each position).  The per-slot
    Toeplitz coefficients of G_d and of S = sum_m w_m w_m^H + G_d are computed once here.
    """

    def __init__(self, scn: Scenario, W: np.ndarray, Gd: np.ndarray, use_numba: bool = True) -> None:
        self.scn = scn
        self.W = np.ascontiguousarray(W, dtype=complex)
        self.Gd = np.ascontiguousarray(Gd, dtype=complex)
        if self.W.ndim != 3 or self.Gd.ndim != 3:
            raise ValueError('SlotChannel: expected W (P, M, N) and Gd (P, N, N)')
        self.compiled = bool(use_numba and AVAILABLE)
        self.hq = np.ascontiguousarray(toeplitz_coefficients(self.Gd))
        self.hs = np.ascontiguousarray(toeplitz_coefficients(channel._sensing_cov(self.W, self.Gd)))
        self.users = np.ascontiguousarray(scn.users, dtype=float)
        self.targets = np.ascontiguousarray(scn.targets, dtype=float)

    def _args(self, pos: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.ascontiguousarray(pos, dtype=float).reshape(-1, 2)
        s = np.ascontiguousarray(slot, dtype=np.int64).reshape(-1)
        if s.shape[0] != p.shape[0]:
            raise ValueError('SlotChannel: pos and slot lengths differ')
        if s.size and (s.min() < 0 or s.max() >= self.W.shape[0]):
            raise ValueError('SlotChannel: slot index out of range')
        return p, s

    def user_rates_and_gradients(self, pos: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """R_m of eq. (11) (K, M) and dR_m/d(x, y) (K, M, 2); as ``channel.user_rates_and_gradients``."""
        p, s = self._args(pos, slot)
        if not self.compiled:
            return channel.user_rates_and_gradients(p, self.W[s], self.Gd[s], self.scn)
        scn = self.scn
        M = self.users.shape[0]
        rates = np.empty((p.shape[0], M))
        grad = np.empty((p.shape[0], M, 2))
        _rates_jit(p, s, self.users, self.W, self.hq, float(scn.altitude), float(scn.path_loss_exponent),
                   float(np.sqrt(scn.beta0)), float(scn.noise_power_w), rates, grad)
        return rates, grad

    def weighted_sum_rate_and_gradient(self, pos: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """sum_m rho_m R_m (K,) and its (x, y) gradient (K, 2) (objective of (P2.2n))."""
        r, dr = self.user_rates_and_gradients(pos, slot)
        w = self.scn.user_weights
        return r @ w, np.einsum('...mi,m->...i', dr, w)

    def beam_pattern_gains_and_gradients(self, pos: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Received gains Theta_r,j of eq. (12) (K, J) and d/d(x, y) (K, J, 2)."""
        p, s = self._args(pos, slot)
        if not self.compiled:
            return channel.beam_pattern_gains_and_gradients(p, self.W[s], self.Gd[s], self.scn)
        scn = self.scn
        J = self.targets.shape[0]
        gains = np.empty((p.shape[0], J))
        grad = np.empty((p.shape[0], J, 2))
        _gains_jit(p, s, self.targets, self.hs, float(scn.altitude), float(scn.path_loss_exponent),
                   gains, grad)
        return gains, grad
