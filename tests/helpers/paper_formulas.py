"""The paper's channel, rate and gain formulas (4)-(12), written for the tests independently of
isac_beamformer.channel (plain loops over users and targets, one UAV position at a time), so that
a test can check the product's numbers against a second implementation of the same equations."""
from __future__ import annotations

import numpy as np

HALF_WAVELENGTH = 0.5      # d / lambda of the vertical ULA (half-wavelength spacing)


def steering(pos, q, scn) -> tuple[np.ndarray, float]:
    """b(p, q) of (5) with the angle of departure (6), and the distance d(p, q)."""
    d = float(np.sqrt((pos[0] - q[0]) ** 2 + (pos[1] - q[1]) ** 2 + scn.altitude ** 2))
    cos_phi = scn.altitude / d
    n = np.arange(scn.num_antennas)
    return np.exp(1j * 2.0 * np.pi * HALF_WAVELENGTH * n * cos_phi), d


def user_channel(pos, m: int, scn) -> np.ndarray:
    """g_m(p) = sqrt(beta_m) b(p, p_m), (4) and (7)."""
    b, d = steering(pos, scn.users[m], scn)
    return np.sqrt(scn.beta0 / d ** scn.path_loss_exponent) * b


def covariances(w: np.ndarray) -> np.ndarray:
    """W_m = w_m w_m^H for the rows w_m of w (M, N)."""
    return np.einsum('mi,mj->mij', w, w.conj())


def paper_rates(pos, w: np.ndarray, gd: np.ndarray, scn) -> np.ndarray:
    """R_m = log2(1 + phi_m) of (11), phi_m of (10), for beams w (M, N) and G_d (N, N), in W."""
    M = scn.num_users
    rates = np.empty(M)
    for m in range(M):
        g = user_channel(pos, m, scn)
        sig = abs(np.vdot(g, w[m])) ** 2
        interf = sum(abs(np.vdot(g, w[i])) ** 2 for i in range(M) if i != m) + np.vdot(g, gd @ g).real
        rates[m] = np.log2(1.0 + sig / (interf + scn.noise_power_w))
    return rates


def paper_gains(pos, S: np.ndarray, scn) -> np.ndarray:
    """Received beam-pattern gains Theta_r,j of (12) for the transmit covariance S = sum W_m + G_d."""
    out = np.empty(scn.num_targets)
    for j in range(scn.num_targets):
        b, d = steering(pos, scn.targets[j], scn)
        out[j] = np.vdot(b, S @ b).real / d ** scn.path_loss_exponent
    return out


def beams_gains(pos, w: np.ndarray, gd: np.ndarray, scn) -> np.ndarray:
    """(12) for beams w (M, N) and G_d."""
    return paper_gains(pos, covariances(w).sum(axis=0) + gd, scn)
