"""Air-to-ground LoS channel, user rates and beam-pattern gains (paper Section II-A, eqs. (4)-(12)).

Everything is vectorised over K UAV positions ``pos`` (K, 2) at the scenario altitude z_u, with
per-position beams ``W`` (K, M, N) (row m is w_m) and sensing covariances ``Gd`` (K, N, N).
Single positions (2,) / beams (M, N) / (N, N) are accepted and the leading axis is then dropped.

Conventions: the ULA is vertical with half-wavelength spacing (d = lambda/2), so by (5)-(6)
b_n = exp(i*pi*n*cos(phi)) with cos(phi) = z_u / d(p, q): the steering vector depends on the
UAV-ground distance only.  ``g^H w`` is sum_n conj(g_n) w_n.

The ``*_and_gradients`` variants return exact derivatives with respect to the UAV (x, y); the
only dependence on the position is through the distance, d(d)/d(x, y) = (p - q) / d.
"""
from __future__ import annotations

import numpy as np

from isac_common.scenario import Scenario

LN2 = np.log(2.0)


def _as_batch(pos: np.ndarray) -> tuple[np.ndarray, bool]:
    p = np.asarray(pos, dtype=float)
    single = p.ndim == 1
    return (p[None, :] if single else p), single


def _beams_batch(W: np.ndarray, Gd: np.ndarray, single: bool) -> tuple[np.ndarray, np.ndarray]:
    W = np.asarray(W, dtype=complex)
    Gd = np.asarray(Gd, dtype=complex)
    if single:
        W, Gd = W[None], Gd[None]
    return W, Gd


def distances(pos: np.ndarray, points: np.ndarray, altitude: float) -> tuple[np.ndarray, np.ndarray]:
    """3-D distance d(p, q) between UAV positions (K, 2) at ``altitude`` and ground points (Q, 2).

    Returns ``d`` (K, Q) and ``dd_dxy`` (K, Q, 2) = (p - q) / d.
    """
    p, _ = _as_batch(pos)
    diff = p[:, None, :] - np.asarray(points, dtype=float)[None, :, :]
    d = np.sqrt(np.einsum('kqi,kqi->kq', diff, diff) + altitude * altitude)
    return d, diff / d[..., None]


def _steering_from_distance(d: np.ndarray, altitude: float, n_ant: int) -> np.ndarray:
    """Eqs. (5)-(6): b_n = exp(i*pi*n*z_u/d), shape d.shape + (N,)."""
    n = np.arange(n_ant)
    return np.exp(1j * np.pi * (altitude / d)[..., None] * n)


def steering_vectors(pos: np.ndarray, points: np.ndarray, scn: Scenario) -> np.ndarray:
    """Transmit array response b(p, q) of eqs. (5)-(6), shape (K, Q, N) (or (Q, N) for one position)."""
    p, single = _as_batch(pos)
    d, _ = distances(p, points, scn.altitude)
    b = _steering_from_distance(d, scn.altitude, scn.num_antennas)
    return b[0] if single else b


def channels(pos: np.ndarray, scn: Scenario) -> np.ndarray:
    """User channels g_m(p) = sqrt(beta_m) b(p, p_m), eq. (7); shape (K, M, N)."""
    p, single = _as_batch(pos)
    d, _ = distances(p, scn.users, scn.altitude)
    b = _steering_from_distance(d, scn.altitude, scn.num_antennas)
    g = (np.sqrt(scn.beta0) * d ** (-0.5 * scn.path_loss_exponent))[..., None] * b
    return g[0] if single else g


def _channel_gradients(p: np.ndarray, scn: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """g (K, M, N), dg/dd (K, M, N) and dd/dxy (K, M, 2)."""
    d, dd = distances(p, scn.users, scn.altitude)
    z, a = scn.altitude, scn.path_loss_exponent
    n = np.arange(scn.num_antennas)
    b = _steering_from_distance(d, z, scn.num_antennas)
    amp = np.sqrt(scn.beta0) * d ** (-0.5 * a)
    g = amp[..., None] * b
    # d/dd of d^(-a/2) exp(i pi n z / d) = g * (-a/(2d) - i pi n z / d^2)
    dg = g * (-0.5 * a / d[..., None] - 1j * np.pi * z * n / (d * d)[..., None])
    return g, dg, dd


def _rates_from_forms(sig_all: np.ndarray, own: np.ndarray, noise: float) -> np.ndarray:
    """R_m = log2(1 + own / (total - own + sigma^2)), eqs. (10)-(11) (log-difference form of (27))."""
    interf = sig_all - own + noise
    return np.log2(interf + own) - np.log2(interf)


def _forms(g: np.ndarray, W: np.ndarray, Gd: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A[k, m, i] = g_m^H w_i, q[k, m] = g_m^H Gd g_m, Gg = Gd g_m (K, M, N)."""
    gc = g.conj()
    A = gc @ W.transpose(0, 2, 1)                     # (K, M, M)
    Gg = g @ Gd.transpose(0, 2, 1)                    # row m: (Gd g_m)^T
    q = np.einsum('kmn,kmn->km', gc, Gg).real
    return A, q, Gg


def _received_powers(pos: np.ndarray, W: np.ndarray, Gd: np.ndarray, scn: Scenario):
    """|g_m^H w_j|^2 (K, M, M), its diagonal (the wanted powers, (K, M)), g_m^H G_d g_m (K, M)
    and whether ``pos`` was a single point: the terms of eq. (10)."""
    p, single = _as_batch(pos)
    W, Gd = _beams_batch(W, Gd, single)
    A, q, _ = _forms(channels(p, scn), W, Gd)
    P = np.abs(A) ** 2
    return P, np.einsum('kmm->km', P), q, single


def user_rates(pos: np.ndarray, W: np.ndarray, Gd: np.ndarray, scn: Scenario) -> np.ndarray:
    """Achievable rates R_m = log2(1 + phi_m), eq. (11), in bit/s/Hz; shape (K, M)."""
    P, own, q, single = _received_powers(pos, W, Gd, scn)
    r = _rates_from_forms(P.sum(axis=2) + q, own, scn.noise_power_w)
    return r[0] if single else r


def user_rates_at(pos: np.ndarray, W: np.ndarray, Gd: np.ndarray, scn: Scenario, users: np.ndarray,
                  present: np.ndarray | None = None) -> np.ndarray:
    """Rates (11) (K, M) with the users at ``users`` (K, M, 2) -- their position at each of the K
    samples (users that move: issue 26) -- instead of the scenario's; an absent user
    (``present`` (K, M) false) receives rate 0 (its beam, if any, still interferes)."""
    p, _ = _as_batch(pos)
    W, Gd = _beams_batch(W, Gd, False)
    u = np.asarray(users, float).reshape(len(p), -1, 2)
    diff = p[:, None, :] - u
    d = np.sqrt(np.einsum('kmi,kmi->km', diff, diff) + scn.altitude ** 2)
    g = (np.sqrt(scn.beta0) * d ** (-0.5 * scn.path_loss_exponent))[..., None] * \
        _steering_from_distance(d, scn.altitude, scn.num_antennas)
    A, q, _ = _forms(g, W, Gd)
    P = np.abs(A) ** 2
    r = _rates_from_forms(P.sum(axis=2) + q, np.einsum('kmm->km', P), scn.noise_power_w)
    return r if present is None else np.where(np.asarray(present, bool).reshape(r.shape), r, 0.0)


def weighted_sum_rate(pos: np.ndarray, W: np.ndarray, Gd: np.ndarray, scn: Scenario) -> np.ndarray:
    """sum_m rho_m R_m (objective of (P2.2n)), shape (K,)."""
    return user_rates(pos, W, Gd, scn) @ scn.user_weights


def user_rates_and_gradients(pos: np.ndarray, W: np.ndarray, Gd: np.ndarray,
                             scn: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Rates (K, M) of eq. (11) and their exact gradients d R_m / d(x, y), shape (K, M, 2).

    With T_m = sum_i |g_m^H w_i|^2 + g_m^H Gd g_m and I_m = T_m - |g_m^H w_m|^2,
    R_m = log2(T_m + sigma^2) - log2(I_m + sigma^2).
    """
    p, single = _as_batch(pos)
    W, Gd = _beams_batch(W, Gd, single)
    g, dg, dd = _channel_gradients(p, scn)
    A, q, Gg = _forms(g, W, Gd)
    P = np.abs(A) ** 2
    own = np.einsum('kmm->km', P)
    total = P.sum(axis=2) + q
    noise = scn.noise_power_w
    rates = _rates_from_forms(total, own, noise)
    # d|g^H w_i|^2/dd = 2 Re(conj(A) * (dg^H w_i)); d(g^H G g)/dd = 2 Re(dg^H G g)
    dA = dg.conj() @ W.transpose(0, 2, 1)
    dP = 2.0 * np.real(A.conj() * dA)
    dq = 2.0 * np.real(np.einsum('kmn,kmn->km', dg.conj(), Gg))
    dtotal = dP.sum(axis=2) + dq
    down = np.einsum('kmm->km', dP)
    dR_dd = (dtotal / (total + noise) - (dtotal - down) / (total - own + noise)) / LN2
    grad = dR_dd[..., None] * dd
    return (rates[0], grad[0]) if single else (rates, grad)


def weighted_sum_rate_and_gradient(pos: np.ndarray, W: np.ndarray, Gd: np.ndarray,
                                   scn: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Weighted sum rate (K,) and its gradient w.r.t. (x, y), (K, 2)."""
    r, dr = user_rates_and_gradients(pos, W, Gd, scn)
    w = scn.user_weights
    return r @ w, np.einsum('...mi,m->...i', dr, w)


def _sensing_cov(W: np.ndarray, Gd: np.ndarray) -> np.ndarray:
    """S = sum_m w_m w_m^H + Gd, (K, N, N)."""
    return W.transpose(0, 2, 1) @ W.conj() + Gd


def beam_pattern_gains(pos: np.ndarray, W: np.ndarray, Gd: np.ndarray, scn: Scenario,
                       received: bool = True) -> np.ndarray:
    """Beam-pattern gain at every target, shape (K, J).

    Transmit gain Theta_t,j = b_j^H (sum_m w_m w_m^H + Gd) b_j (below eq. (11)); with
    ``received=True`` (default) the received gain Theta_r,j = Theta_t,j / d_j^alpha of eq. (12), in W.
    """
    p, single = _as_batch(pos)
    W, Gd = _beams_batch(W, Gd, single)
    d, _ = distances(p, scn.targets, scn.altitude)
    b = _steering_from_distance(d, scn.altitude, scn.num_antennas)
    S = _sensing_cov(W, Gd)
    tg = np.einsum('kjn,kjn->kj', b.conj(), b @ S.transpose(0, 2, 1)).real
    out = tg * d ** (-scn.path_loss_exponent) if received else tg
    return out[0] if single else out


def beam_pattern_gains_and_gradients(pos: np.ndarray, W: np.ndarray, Gd: np.ndarray,
                                     scn: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Received gains Theta_r,j (K, J) of eq. (12) and exact d/d(x, y), (K, J, 2)."""
    p, single = _as_batch(pos)
    W, Gd = _beams_batch(W, Gd, single)
    d, dd = distances(p, scn.targets, scn.altitude)
    z, a = scn.altitude, scn.path_loss_exponent
    n = np.arange(scn.num_antennas)
    b = _steering_from_distance(d, z, scn.num_antennas)
    db = b * (-1j * np.pi * z * n / (d * d)[..., None])
    S = _sensing_cov(W, Gd)
    Sb = b @ S.transpose(0, 2, 1)
    tg = np.einsum('kjn,kjn->kj', b.conj(), Sb).real
    dtg = 2.0 * np.einsum('kjn,kjn->kj', db.conj(), Sb).real
    da = d ** (-a)
    gains = tg * da
    dgain_dd = dtg * da - a * tg * da / d
    grad = dgain_dd[..., None] * dd
    return (gains[0], grad[0]) if single else (gains, grad)


def maximum_ratio_schedule(positions: np.ndarray, scn: Scenario) -> list:
    """A closed-form beam schedule, one slot per position (no solver): maximum-ratio beams
    w_m = conj(h_m)/|h_m| sqrt(P_max / 2M) toward each user and half of P_max as an isotropic
    sensing covariance G_d = (P_max / 2N) I. Slots carry ``w``, ``gd`` and ``status`` like the
    slot solver's results: a cheap, fixed schedule for benchmarks and tests of the trajectory step."""
    from types import SimpleNamespace
    N, M = scn.num_antennas, scn.num_users
    out = []
    for p in np.asarray(positions, float).reshape(-1, 2):
        h = channels(p[None], scn)[0]
        w = np.conj(h) / np.linalg.norm(h, axis=-1, keepdims=True) * np.sqrt(0.5 * scn.p_max_w / M)
        out.append(SimpleNamespace(w=w.astype(complex), gd=np.eye(N, dtype=complex) * (0.5 * scn.p_max_w / N),
                                   status='optimal'))
    return out
