"""Feasibility of an iterate (power (25a), gains (25b)/(12) at every grid point), the max-min sensing
covariance, the design level of (12) and the start points of the SCA."""
from __future__ import annotations

from typing import Any

import numpy as np

from .conic import _basis, _functionals, _maxmin_problem, _solve_conic, _unembed
from .geometry import _clip_psd, _grid_ratios, _rank_one, _Slot
from .options import SolverOptions
from .prop1 import _Point
from .result import SlotResult
from .working_set import _bucket, _refine_working_set


def _feasibility(sl: _Slot, Xs: np.ndarray, G: np.ndarray) -> tuple[float, np.ndarray]:
    """Relative slack of the power constraint (25a) and of every sensing constraint (25b)."""
    S = Xs.sum(axis=0) + G
    p_slack = 1.0 - float(np.trace(S).real)
    return p_slack, (_grid_ratios(sl, S) - 1.0).ravel()     # (12) at every grid point of the slot


def _make_feasible(sl: _Slot, V: np.ndarray, G: np.ndarray, opts: SolverOptions
                   ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Scale down a tiny power excess (from clipping / solver tolerance); report feasibility."""
    Xs = _rank_one(V)
    p_slack, s_slack = _feasibility(sl, Xs, G)
    if p_slack < 0:
        f = 1.0 / (1.0 - p_slack)
        V, G = V * np.sqrt(f), G * f
        Xs = _rank_one(V)
        p_slack, s_slack = _feasibility(sl, Xs, G)
    ok = p_slack >= -opts.feas_tol and bool(np.all(s_slack >= -opts.feas_tol))
    if not ok and p_slack >= -opts.feas_tol and len(sl.path) > 1 and float(np.min(s_slack)) > -opts.repair_max:
        # a slot path: interior-point tolerance can leave a grid gain a hair below its threshold.
        # Mix in the max-min sensing covariance S* (ratio t* >= 1 everywhere, tr 1): gains are
        # linear in S, so (1 - theta) S + theta S* meets (12) at every point for the theta below;
        # beams stay rank one (scaled by sqrt(1 - theta)), G_d stays PSD, power stays <= 1.
        if sl.sense is None:
            sl.sense = _max_min_ratio(sl, opts)
        t_s, S_s = sl.sense
        r = s_slack + 1.0
        if t_s > 1.0:
            theta = float(np.max(np.clip((1.0 - r) / (t_s - r), 0.0, None))) * (1.0 + 1e-6)
            if theta <= opts.repair_max * 10:
                V, G = V * np.sqrt(1.0 - theta), (1.0 - theta) * G + theta * np.asarray(S_s, complex)
                p_slack, s_slack = _feasibility(sl, _rank_one(V), G)
                ok = p_slack >= -opts.feas_tol and bool(np.all(s_slack >= -opts.feas_tol))
    return V, G, ok


def _max_min_ratio(sl: _Slot, opts: SolverOptions) -> tuple[float, np.ndarray]:
    """Largest t with a_j^H S a_j >= t c_j for all j under tr S <= 1 (scaled), and its S."""
    N = sl.h.shape[1]
    pos_all = sl.c_all > 0
    if not np.any(pos_all):
        return np.inf, np.eye(N) / N
    iso = np.eye(N) / N
    # isotropic covariance: a^H (I/N) a = 1/N for unit a, at every grid point
    t_iso = float(np.min(1.0 / N / sl.c_all[pos_all]))
    # the span of every steering vector of the path (tiny: they depend on the distance only)
    U = _basis(sl.a_all[pos_all], 1e-9, opts.seed)
    best_t, best_S = t_iso, iso
    for _round in range(opts.ws_max_rounds + 1):
        pos_j = sl.c > 0
        a, c = sl.a[pos_j], sl.c[pos_j]
        L = len(c)
        Lp = L if len(sl.path) == 1 else _bucket(L)
        pr = _maxmin_problem(U.shape[1], Lp)
        B = _functionals(a, U) / c[:, None]
        pr.B.value = B[np.arange(Lp) % L]          # padding repeats rows: the same constraints
        for attempt in range(opts.max_retries):
            st = _solve_conic(pr.prob, opts, attempt)
            if st == 'optimal':
                break
        else:
            return best_t, best_S   # the best certificate found (isotropic at worst)
        S = _clip_psd(_unembed(pr.Z.value, U))
        S = S / max(float(np.trace(S).real), 1e-300)
        r = _grid_ratios(sl, S)
        t = float(np.min(r))        # achieved on the whole grid: a valid certificate
        if t > best_t:
            best_t, best_S = t, S
        t_ws = float(pr.t.value) if pr.t.value is not None else t
        # the working-set optimum bounds the grid optimum from above: stop when they meet
        if len(sl.path) == 1 or t >= t_ws * (1.0 - opts.ws_tol) or not _refine_working_set(
                sl, S, opts.ws_tol, level=t_ws):
            break
    return best_t, best_S


def _initial_point(sl: _Slot, S_sense: np.ndarray, t_sense: float) -> _Point:
    """Documented feasible start: all of P_max in the sensing covariance G_d, no user beams.

    S_sense is isotropic (I/N) when that meets every threshold, else the max-min gain covariance;
    both have tr = P_max and meet the thresholds (t_sense >= 1).  Starting from here the SCA
    reached the better stationary points seen on the paper scenario (32.84 / 22.27), whereas a start
    with power on maximum-ratio beams to all users stalled in a worse one at (500, 420).
    """
    M, N = sl.num_users, sl.h.shape[1]
    return _Point(np.zeros((M, N), complex), np.asarray(S_sense, dtype=complex))


def _point_from_warm(sl: _Slot, warm: Any, opts: SolverOptions) -> _Point | None:
    """Warm start from a SlotResult or (w, gd) in watts; None if not feasible at this position."""
    if isinstance(warm, SlotResult):
        w, gd = warm.w, warm.gd
    else:
        w, gd = warm
    P = sl.scn.p_max_w
    V = np.asarray(w, dtype=complex) / np.sqrt(P)
    G = np.asarray(gd, dtype=complex) / P
    if V.shape != (sl.num_users, sl.h.shape[1]) or G.shape != (sl.h.shape[1],) * 2 or not np.all(np.isfinite(V)):
        return None
    G = _clip_psd(0.5 * (G + G.conj().T))
    V, G, ok = _make_feasible(sl, V, G, opts)
    if not ok:
        return None
    return _Point(V, G)


def _mix_sensing(sl: _Slot, V: np.ndarray, opts: SolverOptions, target: float = 1.0
                 ) -> tuple[np.ndarray, np.ndarray, bool]:
    """Beams V (whole budget, G_d = 0) made to meet (12) at every grid point with ratio ``target``
    (relative to the design level) by mixing in the max-min sensing covariance S* (``sl.sense``,
    grid ratios r_S >= t*, tr 1; needs t* > target): gains are linear in S, so sqrt(1 - theta) V with
    G_d = theta S* has ratios (1 - theta) r_V + theta r_S, >= target at every grid point for the
    smallest such theta; power stays 1, beams stay rank one, G_d PSD.  Returns (V, G_d, feasible)."""
    N = V.shape[1]
    if sl.sense is None:
        sl.sense = _max_min_ratio(sl, opts)
    t_s, S_s = sl.sense
    r = _grid_ratios(sl, _rank_one(V).sum(axis=0))
    short = r < target
    if not t_s > target or not np.any(short):
        return V, np.zeros((N, N), complex), False
    r_s = _grid_ratios(sl, np.asarray(S_s, complex))[short]
    theta = min(1.0, float(np.max((target - r[short]) / (r_s - r[short]))) * (1.0 + 1e-6))
    return _make_feasible(sl, V * np.sqrt(1.0 - theta), theta * np.asarray(S_s, complex), opts)


def _design_sensing(sl: _Slot, opts: SolverOptions) -> tuple[float, np.ndarray]:
    """Sensing feasibility first: (t*, S*) with t* the max-min gain ratio (12) over the design points
    (isotropic when that suffices), relative to the nominal thresholds; sets ``sl.sense``.

    Slot path with ``path_gain_margin`` m > 0: the design level of (12) becomes
    min(1 + m, t*) Theta_th at the grid points (``sl.c_all`` scaled, ``sl.sense`` relative to it), so
    that the gains also hold between the sampled points.  Reported ratios (:func:`_result`) stay
    relative to the nominal Theta_th."""
    N = sl.h.shape[1]
    pos_all = sl.c_all > 0
    if not np.any(pos_all):
        sl.sense = (np.inf, np.eye(N) / N)
        return sl.sense
    margin = opts.path_gain_margin if len(sl.path) > 1 else 0.0
    t_iso = float(np.min(1.0 / N / sl.c_all[pos_all]))
    if t_iso >= 1.0 + margin:
        t_sense, S_sense = t_iso, np.eye(N) / N
    else:
        t_sense, S_sense = _max_min_ratio(sl, opts)
    sl.sense = (t_sense, S_sense)
    if margin > 0 and t_sense >= 1.0:
        level = min(1.0 + margin, t_sense)
        sl.c_all = sl.c_all * level
        sl.sense = (t_sense / level, S_sense)
    return t_sense, S_sense
