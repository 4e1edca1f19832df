""":func:`solve_slot`: (P2.2n) by SCA over (P2.5)^(k) at one position or along a slot's path."""
from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from isac_common.scenario import Scenario

from .feasibility import _design_sensing, _initial_point, _make_feasible, _mix_sensing, _point_from_warm
from .geometry import _rank_one, _slot, _true_rate
from .options import SolverError, SolverOptions
from .polish import _guess_users, _polish, _surrogate_beams
from .prop1 import _active_users, _Point
from .result import _result, SlotResult, unreachable_message
from .step import _sca_step
from .warm import _skip, _warm_move, _warm_polish


def solve_slot(scn: Scenario, position: np.ndarray, warm_start: Any = None,
               options: SolverOptions | None = None) -> SlotResult:
    """Solve (P2.2n) by SCA over (P2.5)^(k) (eqs. (25)-(32)) at one UAV position (2,), or for a
    whole slot over its predicted path (K, 2) (uniform time grid, e.g. the RK4 grid points of the
    slot): slot-average rate objective and the gain constraints (12) at every point (see the
    module docstring).

    ``warm_start``: a :class:`SlotResult` or ``(w, gd)`` in watts (e.g. the neighbouring slot); used
    when feasible on the whole path, else the documented feasible start of :func:`_initial_point`.
    Never raises on infeasible thresholds or solver trouble: see ``status`` / ``message``
    (ValueError only for non-finite positions).
    """
    opts = options or SolverOptions()
    t_start = time.perf_counter()
    if warm_start is not None and opts.skip_move_m > 0:
        res = _skip(scn, position, warm_start, opts)
        if res is not None:
            res.solve_time_s = time.perf_counter() - t_start
            return res
    sl = _slot(scn, position, opts.objective_points, opts.ws_seed)
    M, N = sl.num_users, sl.h.shape[1]
    if warm_start is not None and len(sl.path) > 1 and opts.warm_polish_move_m > 0 and opts.polish:
        move = _warm_move(scn, position, warm_start)
        if move <= opts.warm_polish_move_m:
            res = _warm_polish(sl, warm_start, move, opts)
            if res is not None:
                res.solve_time_s = time.perf_counter() - t_start
                return res
    t_sense, S_sense = _design_sensing(sl, opts)
    if t_sense < 1.0:
        res = _result(sl, np.zeros((M, N), complex), S_sense.astype(complex), status='infeasible',
                      message='', sca_iterations=0, solve_time_s=0.0)
        res.message = unreachable_message(res)
        res.solve_time_s = time.perf_counter() - t_start
        return res
    pt = _point_from_warm(sl, warm_start, opts) if warm_start is not None else None
    msgs: list[str] = []
    if pt is None:
        if warm_start is not None:
            msgs.append('warm start infeasible here; feasible default start used')
        pt = _initial_point(sl, S_sense, t_sense)
    level = 0
    active = _active_users(sl, pt.V, pt.G, opts) if opts.drop_users else list(range(M))
    multi = len(sl.path) > 1
    R_prev, _ = _true_rate(sl, pt.Xs, pt.G)
    hist, shist = [R_prev], []
    n_polish = 0
    if multi and opts.polish and opts.polish_first and not np.any(np.abs(pt.V) > 0):
        # cold start (no beams): a beam-space first step (rank-one maximiser of (28) at the start,
        # then polished); kept only if it meets (12) everywhere and raises the rate.  The SCA steps
        # below then start from it, the first one verifying it.
        V1, G1, ok = _make_feasible(sl, _surrogate_beams(sl, pt, opts), np.zeros_like(pt.G), opts)
        if not ok and opts.mix_first:
            # enough S* for the polish to apply (it needs a grid gain ratio of polish_min_ratio),
            # else just enough for (12)
            V0 = V1
            V1, G1, ok = _mix_sensing(sl, V0, opts, target=opts.polish_min_ratio)
            if not ok:
                V1, G1, ok = _mix_sensing(sl, V0, opts)
        if ok:
            R1, _ = _true_rate(sl, _rank_one(V1), G1)
            pol = _polish(sl, _Point(V1, G1), R1,
                          opts if opts.polish_sensing_first else replace(opts, polish_sensing=False))
            cand = pol if pol is not None else (_Point(V1, G1), R1)
            if cand[1] > R_prev:
                pt, R_prev = cand
                hist.append(R_prev)
                n_polish += 1
                active = _active_users(sl, pt.V, pt.G, opts) if opts.drop_users else active
                msgs.append('beam-space first step')
    if multi and opts.drop_users and opts.guess_users and not active:
        active = _guess_users(sl, pt, opts)
    n_solves, t_sdp, e_prop, lam_min_all = 0, 0.0, 0.0, np.inf
    status, it, polished, converged = 'optimal', 0, n_polish > 0, False
    cap = min(opts.max_iterations, opts.max_slot_iterations) if multi else opts.max_iterations
    try:
        for it in range(1, cap + 1):
            pt_new, active_new, level, info = _sca_step(sl, pt, level, active, opts)
            n_solves += info.sdp_solves
            t_sdp += info.sdp_time
            msgs.extend(info.messages)
            e_prop = max(e_prop, abs(info.surrogate_rec - info.surrogate_sdp) / max(abs(info.surrogate_sdp), 1e-12))
            lam_min_all = min(lam_min_all, info.lam_min)
            R, _ = _true_rate(sl, pt_new.Xs, pt_new.G)
            shist.append(info.surrogate_sdp)
            if multi and R < R_prev:
                # the rank-one step of a slot is not exact (see Proposition 1 above): never go down
                msgs.append(f'SCA stopped: rank-one step would lower the slot rate ({R:.6g} < {R_prev:.6g})'
                            + ('; polished beams kept' if polished else ''))
                converged = True
                break
            polished = False
            hist.append(R)
            pt, active = pt_new, active_new
            if abs(R - R_prev) <= opts.rel_tol * max(abs(R), 1e-12):
                converged = True
                break
            R_prev = R
            if multi and opts.polish and it >= opts.polish_after and it < cap:
                pol = _polish(sl, pt, R, opts)
                if pol is not None:
                    # the next SCA step starts at the polished beams: it verifies them (no ascent
                    # left: stop there) or continues the ascent
                    pt, R_prev = pol
                    hist.append(R_prev)
                    active = _active_users(sl, pt.V, pt.G, opts) if opts.drop_users else active
                    n_polish += 1
                    polished = True
        else:
            msgs.append(f'SCA iteration cap {cap} reached')
    except SolverError as exc:
        status = 'error'
        msgs.append(str(exc))
    return _result(sl, pt.V, pt.G, status=status, message='; '.join(msgs) or 'converged',
                   sca_iterations=it, solve_time_s=time.perf_counter() - t_start,
                   sdp_solves=n_solves, sdp_time_s=t_sdp, history=hist if opts.record_history else [],
                   surrogate_history=shist if opts.record_history else [],
                   prop1_max_rel_error=e_prop, prop1_min_eig_gd=float(lam_min_all),
                   active_users=tuple(active), polish_steps=n_polish, converged=converged and status == 'optimal')
