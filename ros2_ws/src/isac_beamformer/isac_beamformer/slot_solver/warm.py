"""Warm-start shortcuts of :func:`~isac_beamformer.slot_solver.solve_slot`: the skip
(``skip_move_m``) and the polish-only step (``warm_polish_move_m``) for a path that moved little."""
from __future__ import annotations

from typing import Any

import numpy as np

from isac_common.scenario import Scenario

from .feasibility import _make_feasible
from .geometry import _clip_psd, _grid_ratios, _rank_one, _slot, _Slot, _true_rate
from .options import SolverOptions
from .polish import _polish
from .prop1 import _active_users, _Point
from .result import _result, scenario_key, SlotResult


def _skip(scn: Scenario, position: np.ndarray, warm: Any, opts: SolverOptions) -> SlotResult | None:
    """The warm result itself, re-evaluated at the new path, if ``skip_move_m`` allows it: a converged
    optimal :class:`SlotResult` of the same scenario key, designed for a path of the same length
    from which no grid point moved more than ``skip_move_m``, whose beams still meet the power budget
    and (12) at the design level (1 + ``path_gain_margin``) Theta_th at every grid point of the new
    path (to ``feas_tol``, as any accepted SCA iterate).  Else None (the slot is solved)."""
    if not (opts.skip_move_m > 0 and isinstance(warm, SlotResult) and warm.converged and warm.ok
            and warm.design_path is not None):
        return None
    path = np.asarray(position, dtype=float)
    path = path.reshape(1, 2) if path.ndim == 1 else path.reshape(-1, 2)
    old = np.asarray(warm.design_path, dtype=float)
    if old.shape != path.shape or not np.all(np.isfinite(path)):
        return None
    move = float(np.max(np.linalg.norm(path - old, axis=1)))
    if move > opts.skip_move_m or warm.scenario_key != scenario_key(scn):
        return None
    sl = _slot(scn, path, opts.objective_points, opts.ws_seed)
    P = scn.p_max_w
    V = np.asarray(warm.w, dtype=complex) / np.sqrt(P)
    G = np.asarray(warm.gd, dtype=complex) / P
    if V.shape != (sl.num_users, sl.h.shape[1]) or G.shape != (sl.h.shape[1],) * 2:
        return None
    level = 1.0 + (opts.path_gain_margin if len(path) > 1 else 0.0)
    S = _rank_one(V).sum(axis=0) + G
    if float(np.trace(S).real) > 1.0 + opts.feas_tol:
        return None
    if np.any(_grid_ratios(sl, S) < level * (1.0 - opts.feas_tol)):
        return None       # (12) would not hold at the design level somewhere on the new path
    res = _result(sl, V, G, status='optimal',
                  message=f'skipped: path moved {move:.3g} m <= skip_move_m {opts.skip_move_m:g} m since the '
                          'design; power and (12) re-checked at every grid point', sca_iterations=0,
                  solve_time_s=0.0, converged=True, skipped=True, active_users=warm.active_users)
    res.design_path = old.copy()
    return res


def _warm_move(scn: Scenario, position: np.ndarray, warm: Any) -> float:
    """Largest grid-point move [m] from a converged optimal warm :class:`SlotResult`'s design path
    (same scenario key, same path length); inf where that does not apply."""
    if not (isinstance(warm, SlotResult) and warm.converged and warm.ok and warm.design_path is not None):
        return float('inf')
    path = np.asarray(position, dtype=float)
    path = path.reshape(1, 2) if path.ndim == 1 else path.reshape(-1, 2)
    old = np.asarray(warm.design_path, dtype=float)
    if old.shape != path.shape or not np.all(np.isfinite(path)) or warm.scenario_key != scenario_key(scn):
        return float('inf')
    return float(np.max(np.linalg.norm(path - old, axis=1)))


def _warm_polish(sl: _Slot, warm: SlotResult, move: float, opts: SolverOptions) -> SlotResult | None:
    """``warm_polish_move_m``: the warm beams ascended at the new path by :func:`_polish` (no conic
    step), or None when the warm beams do not meet the power budget and (12) at the full design level
    (1 + ``path_gain_margin``) at every grid point of the new path (then the full SCA runs; ``sl`` is
    left as it was).  Measured on the paper scenario's slots moved 0.3-2 m at -40/-25 dBm: the same
    slot rate as the SCA from the same warm start to ~1e-9 relative (worst -2.6e-5), 5-15x less CPU."""
    P = sl.scn.p_max_w
    V = np.asarray(warm.w, dtype=complex) / np.sqrt(P)
    G = np.asarray(warm.gd, dtype=complex) / P
    if V.shape != (sl.num_users, sl.h.shape[1]) or G.shape != (sl.h.shape[1],) * 2 or not np.all(np.isfinite(V)):
        return None
    c_nominal = sl.c_all
    # beams meeting the full margin everywhere prove t* >= 1 + margin: the design level is
    # 1 + margin (as _design_sensing would set) without its max-min conic solve
    sl.c_all = c_nominal * (1.0 + opts.path_gain_margin)
    V, G, ok = _make_feasible(sl, V, _clip_psd(0.5 * (G + G.conj().T)), opts)
    if not ok:
        sl.c_all, sl.sense = c_nominal, None
        return None
    R0, _ = _true_rate(sl, _rank_one(V), G)
    pol = _polish(sl, _Point(V, G), R0, opts)
    pt = pol[0] if pol is not None else _Point(V, G)
    res = _result(sl, pt.V, pt.G, status='optimal',
                  message=f'warm polish only: path moved {move:.3g} m <= warm_polish_move_m '
                          f'{opts.warm_polish_move_m:g} m since the SCA design'
                          + ('' if pol is not None else '; warm beams kept (no ascent)'),
                  sca_iterations=0, solve_time_s=0.0, converged=True, polish_steps=int(pol is not None),
                  active_users=tuple(_active_users(sl, pt.V, pt.G, opts)))
    res.design_path = np.asarray(warm.design_path, dtype=float).copy()
    return res
