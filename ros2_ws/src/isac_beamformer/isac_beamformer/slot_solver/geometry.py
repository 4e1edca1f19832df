"""Scaled slot geometry (:class:`_Slot`: virtual users, grid points, working set of (12)) and the
rate (11), surrogate (28) and interference point (29) evaluated on it (scaling: module docstring
of :mod:`isac_beamformer.slot_solver`)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from isac_beamformer import channel
from isac_common.scenario import Scenario

LN2 = float(np.log(2.0))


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


def _clip_psd(G: np.ndarray) -> np.ndarray:
    lam, Q = np.linalg.eigh(G)
    lam = np.clip(lam, 0.0, None)
    out = (Q * lam) @ Q.conj().T
    return 0.5 * (out + out.conj().T)


def _rank_one(V: np.ndarray) -> np.ndarray:
    return V[:, :, None] * V[:, None, :].conj()
