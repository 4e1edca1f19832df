"""The result of one slot (:class:`SlotResult`), built from a scaled iterate by :func:`_result`
(rates (11) and gains (12) in watts at every point of the slot's path), and its scenario fingerprint."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from isac_beamformer import channel
from isac_common.scenario import Scenario

from .geometry import _Slot


@dataclass
class SlotResult:
    """Beamforming of one slot, in the paper's units (W, bit/s/Hz).

    ``w`` (M, N): row m is w_m; ``gd`` (N, N): G_d.  ``status``: 'optimal', 'infeasible' (thresholds
    unreachable with P_max: ``min_gain_ratio`` is then the largest achievable min_j Theta_r,j /
    Theta_j^th, attained at ``binding_target`` / ``binding_point``, and the beams are the max-min
    sensing covariance) or 'error'.  For a slot path (K positions): ``user_rates`` and
    ``weighted_sum_rate`` are the slot averages (trapezoid over the K points, uniform time grid),
    ``target_gains_w`` the smallest gain of each target over the path, ``min_gain_ratio`` the
    smallest Theta_r,j(p_k) / Theta_j^th over every point and target.
    """

    position: np.ndarray
    w: np.ndarray
    gd: np.ndarray
    user_rates: np.ndarray
    weighted_sum_rate: float
    target_gains_w: np.ndarray
    gain_thresholds_w: np.ndarray
    power_w: float
    status: str
    message: str
    sca_iterations: int
    solve_time_s: float
    min_gain_ratio: float
    sdp_solves: int = 0
    sdp_time_s: float = 0.0
    history: list = field(default_factory=list)        # true weighted sum rate after each iteration
    surrogate_history: list = field(default_factory=list)  # (P2.5)^(k) optimum value per iteration
    prop1_max_rel_error: float = 0.0   # max over solves of |obj(30)-(32) - obj(SDP)| / |obj|
    prop1_min_eig_gd: float = 0.0      # min over solves of lambda_min(G_d~) / P_max before clipping
    active_users: tuple = ()
    # slot mode (several positions): ``position`` is the first one, rates and gains are over the path
    num_points: int = 1                # K positions of the slot the beams were designed for
    binding_point: int = -1            # index k of the point where min_gain_ratio is attained
    binding_target: int = -1           # index j of the target where min_gain_ratio is attained
    working_set_size: int = 0          # (point, target) gain constraints in the final conic problem
    working_set: tuple = ()            # those (k, j) pairs
    polish_steps: int = 0              # slot mode: accepted polishes of the rank-one beams
    converged: bool = False            # the SCA loop stopped at its rel_tol test or at a stationary point
                                       # (not at its iteration cap, not an error)
    design_path: Any = None            # (K, 2) path the beams were designed for (a skipped slot keeps its
                                       # design path: the skip tolerance bounds the move from there)
    scenario_key: str = ''             # :func:`scenario_key` of the scenario they were designed in
    skipped: bool = False              # returned by the skip test of ``SolverOptions.skip_move_m``

    @property
    def ok(self) -> bool:
        return self.status == 'optimal'


def _result(sl: _Slot, V: np.ndarray, G: np.ndarray, **kw: Any) -> SlotResult:
    """Rates (11) and gains (12) recomputed in watts at every point of the slot's path."""
    scn = sl.scn
    P = scn.p_max_w
    w, gd = V * np.sqrt(P), G * P
    K = len(sl.path)
    Wb = np.broadcast_to(w, (K,) + w.shape)
    Gb = np.broadcast_to(gd, (K,) + gd.shape)
    rates = sl.grid_w @ channel.user_rates(sl.path, Wb, Gb, scn)          # (M,) slot averages
    gains = channel.beam_pattern_gains(sl.path, Wb, Gb, scn)              # (K, J)
    th = np.asarray(scn.gain_thresholds_w, float)
    ratio, kb, jb = float('inf'), -1, -1
    if np.any(th > 0):
        r = np.where(th[None, :] > 0, gains / np.where(th > 0, th, 1.0)[None, :], np.inf)
        kb, jb = (int(i) for i in np.unravel_index(int(np.argmin(r)), r.shape))
        ratio = float(r[kb, jb])
    kw.setdefault('min_gain_ratio', ratio)
    kw.setdefault('binding_point', kb)
    kw.setdefault('binding_target', jb)
    return SlotResult(position=sl.pos.copy(), w=w, gd=gd, user_rates=rates,
                      weighted_sum_rate=float(rates @ scn.user_weights), target_gains_w=gains.min(axis=0),
                      gain_thresholds_w=np.array(th), power_w=float(np.sum(np.abs(w) ** 2) + np.trace(gd).real),
                      num_points=K, working_set_size=len(sl.ws), working_set=tuple(sl.ws),
                      design_path=sl.path.copy(), scenario_key=scenario_key(scn), **kw)


def unreachable_message(res: SlotResult) -> str:
    """One line naming the binding target, the point of the slot and by how much the sensing
    threshold is missed (from an 'infeasible' :class:`SlotResult`)."""
    from isac_common.units import ratio_db
    where = f' at point {res.binding_point} of {res.num_points}' if res.num_points > 1 else ''
    return (f'sensing threshold unreachable with P_max: target {res.binding_target}{where}, best '
            f'min gain ratio {res.min_gain_ratio:.6g} ({float(ratio_db(res.min_gain_ratio, 1.0)):+.2f} dB)')


def scenario_key(scn: Scenario) -> str:
    """Fingerprint of everything a slot's beams depend on besides the path: antennas, power, channel
    constants, users and their weights, targets and their thresholds.  A skip (``skip_move_m``) is
    allowed only between results of equal keys, so per-slot scenario copies with other users or
    targets never reuse each other's beams."""
    import hashlib
    hsh = hashlib.sha1()
    for v in (scn.num_antennas, scn.p_max_w, scn.beta0, scn.noise_power_w, scn.path_loss_exponent, scn.altitude):
        hsh.update(np.float64(v).tobytes())
    for a in (scn.users, scn.user_weights, scn.targets, scn.gain_thresholds_w):
        a = np.ascontiguousarray(a, dtype=float)
        hsh.update(np.asarray(a.shape, np.int64).tobytes())
        hsh.update(a.tobytes())
    return hsh.hexdigest()
