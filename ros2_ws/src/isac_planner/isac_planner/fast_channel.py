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

import dataclasses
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


def _slant(px, py, qx, qy, z):  # pragma: no cover - jitted
    """(dx, dy, d, theta) of the UAV at (px, py, z) over the ground point (qx, qy): the offset, the
    distance d of (4) and theta = pi z / d, the phase step of the steering vector (5)-(6)."""
    dx = px - qx
    dy = py - qy
    d = math.sqrt(dx * dx + dy * dy + z * z)
    return dx, dy, d, math.pi * (z / d)


def _rates_kernel(pos, slot, users, Wre, Wim, hq, z, a, sqrtb0, noise, want_grad, rates, grad):  # pragma: no cover - jitted
    """Eqs. (4)-(11): rates[k, m] = R_m and (``want_grad``) grad[k, m, :] = dR_m/d(x, y) at pos[k]
    with slot slot[k]'s beams.  The rates are the same operations either way (bit-identical).

    g_m = sqrt(beta0) d^(-a/2) b(d), A_mi = g_m^H w_i, T_m = sum_i |A_mi|^2 + g_m^H G_d g_m,
    R_m = log2(T_m - |A_mm|^2 + sigma^2 + |A_mm|^2) - log2(T_m - |A_mm|^2 + sigma^2).

    ``users`` (U, M, 2): the users' positions, one set for every slot (U = 1, the paper) or one set
    per slot (U = P: users that move, slot s uses users[s]).
    ``Wre``, ``Wim`` (P, N, M): the beams w_i[n] = W[s, i, n] transposed, real and imaginary
    parts.  The sums A_mi = sum_n conj(b_n) w_i[n] run over n in the outer loop and over the beams
    i in the inner one: the M sums are independent (instruction-level parallelism instead of one
    serial chain per beam), each in the same order of n as a loop per beam, so the numbers are
    the same.
    """
    K = pos.shape[0]
    M = users.shape[1]
    per_slot = users.shape[0] > 1
    N = Wre.shape[1]
    pr = np.empty(N)                  # conj(x)^n = conj(b_n): real and imaginary parts
    pim = np.empty(N)
    ar = np.empty(M)                  # sum_n conj(b_n) w_i[n] and sum_n n conj(b_n) w_i[n]
    ai = np.empty(M)
    anr = np.empty(M)
    ani = np.empty(M)
    for k in range(K):
        s = slot[k]
        u = s if per_slot else 0
        for m in range(M):
            dx, dy, d, th = _slant(pos[k, 0], pos[k, 1], users[u, m, 0], users[u, m, 1], z)
            y = complex(math.cos(th), -math.sin(th))
            p = 1.0 + 0j
            pr[0] = 1.0
            pim[0] = 0.0
            for n in range(1, N):
                p = p * y
                pr[n] = p.real
                pim[n] = p.imag
            for i in range(M):
                ar[i] = 0.0
                ai[i] = 0.0
                anr[i] = 0.0
                ani[i] = 0.0
            for n in range(N):
                xr = pr[n]
                xi = pim[n]
                if want_grad:
                    fn = float(n)
                    for i in range(M):
                        wr = Wre[s, n, i]
                        wi = Wim[s, n, i]
                        tr = xr * wr - xi * wi
                        ti = xr * wi + xi * wr
                        ar[i] += tr
                        ai[i] += ti
                        anr[i] += fn * tr
                        ani[i] += fn * ti
                else:
                    for i in range(M):
                        wr = Wre[s, n, i]
                        wi = Wim[s, n, i]
                        ar[i] += xr * wr - xi * wi
                        ai[i] += xr * wi + xi * wr
            amp = sqrtb0 * d ** (-0.5 * a)
            c1 = -0.5 * a / d                  # d/dd log amp
            c2 = math.pi * z / (d * d)         # conj(db_n/dd) = conj(b_n) * (i n c2)
            tot = 0.0
            dtot = 0.0
            own = 0.0
            down = 0.0
            for i in range(M):
                a_r = amp * ar[i]
                a_i = amp * ai[i]
                mag = a_r * a_r + a_i * a_i
                tot += mag
                if i == m:
                    own = mag
                if want_grad:
                    da_r = amp * (c1 * ar[i] - c2 * ani[i])     # amp (c1 acc + i c2 accn)
                    da_i = amp * (c1 * ai[i] + c2 * anr[i])
                    dmag = 2.0 * (a_r * da_r + a_i * da_i)
                    dtot += dmag
                    if i == m:
                        down = dmag
            # sensing interference g^H G_d g = amp^2 Re(sum_k h_k x^k)
            hs = 0j
            hsn = 0j
            for n in range(N):
                t = hq[s, n] * complex(pr[n], -pim[n])
                hs += t
                hsn += n * t
            a2 = amp * amp
            q = a2 * hs.real
            total = tot + q
            interf = total - own + noise
            rates[k, m] = math.log2(interf + own) - math.log2(interf)
            if want_grad:
                # d/dd: (a2)' = 2 c1 a2, d(x^n)/dd = x^n * (-i n c2)
                dq = 2.0 * c1 * q + a2 * c2 * hsn.imag
                dtotal = dtot + dq
                dr = (dtotal / (total + noise) - (dtotal - down) / (total - own + noise)) / LN2
                grad[k, m, 0] = dr * (dx / d)
                grad[k, m, 1] = dr * (dy / d)


def _gains_kernel(pos, slot, targets, hs, z, a, want_grad, gains, grad):  # pragma: no cover - jitted
    """Eq. (12): gains[k, j] = Theta_r,j = b_j^H S b_j / d_j^a (S = sum_m w_m w_m^H + G_d of slot
    slot[k], through its Toeplitz coefficients ``hs``) and (``want_grad``) grad[k, j, :] =
    dTheta_r,j/d(x, y); the gains are the same operations either way.

    The sums over n run in the outer loop and the targets j in the inner one (J independent
    recurrences x_j^n instead of one serial chain per target), each in the same order of n."""
    K = pos.shape[0]
    J = targets.shape[0]
    N = hs.shape[1]
    dd = np.empty(J)
    xr = np.empty(J)                 # x_j = exp(i pi z / d_j) and the running power x_j^n
    xi = np.empty(J)
    pr = np.empty(J)
    pi_ = np.empty(J)
    ar = np.empty(J)                 # sum_n h_n x_j^n and sum_n n h_n x_j^n
    ai = np.empty(J)
    anr = np.empty(J)
    ani = np.empty(J)
    for k in range(K):
        s = slot[k]
        for j in range(J):
            _, _, d, th = _slant(pos[k, 0], pos[k, 1], targets[j, 0], targets[j, 1], z)
            dd[j] = d
            xr[j] = math.cos(th)
            xi[j] = math.sin(th)
            pr[j] = 1.0
            pi_[j] = 0.0
            ar[j] = 0.0
            ai[j] = 0.0
            anr[j] = 0.0
            ani[j] = 0.0
        for n in range(N):
            hr = hs[s, n].real
            hi = hs[s, n].imag
            fn = float(n)
            for j in range(J):
                tr = hr * pr[j] - hi * pi_[j]
                ti = hr * pi_[j] + hi * pr[j]
                ar[j] += tr
                ai[j] += ti
                if want_grad:
                    anr[j] += fn * tr
                    ani[j] += fn * ti
                qr = pr[j] * xr[j] - pi_[j] * xi[j]
                qi = pr[j] * xi[j] + pi_[j] * xr[j]
                pr[j] = qr
                pi_[j] = qi
        for j in range(J):
            d = dd[j]
            tg = ar[j]
            da = d ** (-a)
            gains[k, j] = tg * da
            if want_grad:
                dx = pos[k, 0] - targets[j, 0]
                dy = pos[k, 1] - targets[j, 1]
                # d(x^n)/dd = x^n * (-i n pi z / d^2): Re(-i t) = Im(t)
                dtg = (math.pi * z / (d * d)) * ani[j]
                dg = dtg * da - a * tg * da / d
                grad[k, j, 0] = dg * (dx / d)
                grad[k, j, 1] = dg * (dy / d)


if AVAILABLE:
    _jit = jit_cached

    _slant = _jit(_slant)             # before the kernels compile: they call it
    _rates_jit = _jit(_rates_kernel)
    _gains_jit = _jit(_gains_kernel)


class SlotChannel:
    """Rates (11) and received gains (12) with exact (x, y) gradients for a per-slot beam schedule.

    ``W`` (P, M, N) and ``Gd`` (P, N, N) are the slots' beams; every evaluation takes positions
    ``pos`` (K, 2) and ``slot`` (K,) (the slot whose beams are used at each position).  The per-slot
    Toeplitz coefficients of G_d and of S = sum_m w_m w_m^H + G_d are computed once here.
    """

    def __init__(self, scn: Scenario, W: np.ndarray, Gd: np.ndarray, use_numba: bool = True,
                 slot_users: np.ndarray | None = None, slot_user_weights: np.ndarray | None = None) -> None:
        """``slot_users`` (P, M, 2) / ``slot_user_weights`` (P, M): users that move (beyond the
        paper): slot s's rates (11) at slot_users[s], weighted by slot_user_weights[s] (0: the
        user is absent in that slot); None: the scenario's users and weights in every slot."""
        self.scn = scn
        self.W = np.ascontiguousarray(W, dtype=complex)
        self.Gd = np.ascontiguousarray(Gd, dtype=complex)
        if self.W.ndim != 3 or self.Gd.ndim != 3:
            raise ValueError('SlotChannel: expected W (P, M, N) and Gd (P, N, N)')
        self.compiled = bool(use_numba and AVAILABLE)
        Wt = self.W.transpose(0, 2, 1)               # (P, N, M): the kernel's inner loop runs over the beams
        self.Wre, self.Wim = np.ascontiguousarray(Wt.real), np.ascontiguousarray(Wt.imag)
        self.hq = np.ascontiguousarray(toeplitz_coefficients(self.Gd))
        self.hs = np.ascontiguousarray(toeplitz_coefficients(channel._sensing_cov(self.W, self.Gd)))
        P, M = self.W.shape[0], self.W.shape[1]
        if slot_users is None:
            self.users = np.ascontiguousarray(np.asarray(scn.users, dtype=float)[None])   # (1, M, 2)
        else:
            self.users = np.ascontiguousarray(slot_users, dtype=float)
            if self.users.shape != (P, M, 2) or not np.all(np.isfinite(self.users)):
                raise ValueError(f'SlotChannel: slot_users must be finite ({P}, {M}, 2), got {self.users.shape}')
        self.slot_weights = None
        if slot_user_weights is not None:
            sw = np.ascontiguousarray(slot_user_weights, dtype=float)
            if sw.shape != (P, M) or not np.all(np.isfinite(sw)) or np.any(sw < 0):
                raise ValueError(f'SlotChannel: slot_user_weights must be finite >= 0 ({P}, {M}), got {sw.shape}')
            self.slot_weights = sw
        self.targets = np.ascontiguousarray(scn.targets, dtype=float)

    def _args(self, pos: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = np.ascontiguousarray(pos, dtype=float).reshape(-1, 2)
        s = np.ascontiguousarray(slot, dtype=np.int64).reshape(-1)
        if s.shape[0] != p.shape[0]:
            raise ValueError('SlotChannel: pos and slot lengths differ')
        if s.size and (s.min() < 0 or s.max() >= self.W.shape[0]):
            raise ValueError('SlotChannel: slot index out of range')
        return p, s

    def _rates(self, pos: np.ndarray, slot: np.ndarray, want_grad: bool) -> tuple[np.ndarray, np.ndarray]:
        p, s = self._args(pos, slot)
        if not self.compiled:
            if self.users.shape[0] == 1:
                return channel.user_rates_and_gradients(p, self.W[s], self.Gd[s], self.scn)
            return self._rates_reference_per_slot(p, s)
        scn, K, M = self.scn, p.shape[0], self.users.shape[1]
        rates = np.empty((K, M))
        grad = np.empty((K, M, 2) if want_grad else (0, 0, 2))
        _rates_jit(p, s, self.users, self.Wre, self.Wim, self.hq, float(scn.altitude), float(scn.path_loss_exponent),
                   float(np.sqrt(scn.beta0)), float(scn.noise_power_w), want_grad, rates, grad)
        return rates, grad

    def _rates_reference_per_slot(self, p: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reference model (isac_beamformer.channel) slot by slot with that slot's users."""
        M = self.users.shape[1]
        rates, grad = np.empty((p.shape[0], M)), np.empty((p.shape[0], M, 2))
        for u in np.unique(s):
            sel = s == u
            scn_u = dataclasses.replace(self.scn, users=self.users[u])
            rates[sel], grad[sel] = channel.user_rates_and_gradients(p[sel], self.W[s[sel]], self.Gd[s[sel]], scn_u)
        return rates, grad

    def _weights(self, s: np.ndarray) -> np.ndarray:
        """(K, M) rate weights of the points' slots (only with per-slot weights)."""
        assert self.slot_weights is not None
        return self.slot_weights[s]

    def user_rates_and_gradients(self, pos: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """R_m of eq. (11) (K, M) and dR_m/d(x, y) (K, M, 2); as ``channel.user_rates_and_gradients``."""
        return self._rates(pos, slot, True)

    def user_rates(self, pos: np.ndarray, slot: np.ndarray) -> np.ndarray:
        """R_m of eq. (11) (K, M) without gradients (the same numbers as
        :meth:`user_rates_and_gradients`, for the value-only evaluations of a line search)."""
        return self._rates(pos, slot, False)[0]

    def weighted_sum_rate_and_gradient(self, pos: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """sum_m rho_m R_m (K,) and its (x, y) gradient (K, 2) (objective of (P2.2n))."""
        r, dr = self.user_rates_and_gradients(pos, slot)
        if self.slot_weights is not None:
            w = self._weights(self._args(pos, slot)[1])
            return np.einsum('km,km->k', r, w), np.einsum('kmi,km->ki', dr, w)
        w = self.scn.user_weights
        return r @ w, np.einsum('...mi,m->...i', dr, w)

    def weighted_sum_rate(self, pos: np.ndarray, slot: np.ndarray) -> np.ndarray:
        """sum_m rho_m R_m (K,) without its gradient (the same numbers)."""
        if self.slot_weights is not None:
            return np.einsum('km,km->k', self.user_rates(pos, slot), self._weights(self._args(pos, slot)[1]))
        return self.user_rates(pos, slot) @ self.scn.user_weights

    def _gains(self, pos: np.ndarray, slot: np.ndarray, want_grad: bool) -> tuple[np.ndarray, np.ndarray]:
        p, s = self._args(pos, slot)
        if not self.compiled:
            return channel.beam_pattern_gains_and_gradients(p, self.W[s], self.Gd[s], self.scn)
        scn, K, J = self.scn, p.shape[0], self.targets.shape[0]
        gains = np.empty((K, J))
        grad = np.empty((K, J, 2) if want_grad else (0, 0, 2))
        _gains_jit(p, s, self.targets, self.hs, float(scn.altitude), float(scn.path_loss_exponent),
                   want_grad, gains, grad)
        return gains, grad

    def beam_pattern_gains_and_gradients(self, pos: np.ndarray, slot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Received gains Theta_r,j of eq. (12) (K, J) and d/d(x, y) (K, J, 2)."""
        return self._gains(pos, slot, True)

    def beam_pattern_gains(self, pos: np.ndarray, slot: np.ndarray) -> np.ndarray:
        """Received gains Theta_r,j of eq. (12) (K, J) without gradients (the same numbers)."""
        return self._gains(pos, slot, False)[0]
