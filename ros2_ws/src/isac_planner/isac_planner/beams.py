"""The beamforming step of Algorithm 1 (problem (P2.2) per slot) as a pluggable callable.

``Beamformer = Callable[[positions (P, 2), warm_starts (list | None)], list of slot results]``; a slot
result needs ``.w`` (M, N) and ``.gd`` (N, N) in watts (``isac_beamformer.slot_solver.SlotResult``
or anything alike, e.g. what the ROS node builds from the ``/isac_beamformer/solve`` response).
"""
from __future__ import annotations

from typing import Any, Callable, Optional, Sequence

import numpy as np

from isac_beamformer import channel
from isac_common.scenario import Scenario

from .moving_users import planning_users, with_slot_users

Beamformer = Callable[[np.ndarray, Optional[Sequence[Any]]], list]


SLOT_SCA_ITERATIONS = 12   # per Algorithm 1 outer iteration; the next one resumes from these beams


def library_beamformer(scn: Scenario, workers: int = 2, options: Any = None,
                       gain_margin: Optional[float] = None, skip_move_m: float = 0.0,
                       warm_polish_move_m: float = 0.0, persistent: bool = True) -> Beamformer:
    """Beamformer backed by ``isac_beamformer.slot_solver.solve_schedule``.

    ``positions`` (P, 2): one design point per slot; (P, K + 1, 2): the slot's grid, slot-integrated
    beams (gains (12) at every grid point, as Theta_r >= (1 + ``gain_margin``) Theta_th: the
    planner's own margin, so that the trajectory step starts inside its penalty's feasible set and
    the 1 ms acceptance check holds between the grid points).  Slot paths get at most
    ``SLOT_SCA_ITERATIONS`` SCA iterations per call (``options`` overrides): Algorithm 1
    warm-starts the next outer iteration from these beams, so the slow slot ascent continues
    there instead of in one long call.  ``skip_move_m`` > 0: a slot whose warm start converged on a
    path no grid point of which moved more than this is not re-solved when its beams still meet
    the power budget and (12) at every grid point of the new path (``SolverOptions.skip_move_m``);
    ``warm_polish_move_m`` > 0: one moved at most this from its last SCA design gets the polish of
    its warm beams at the new path instead of conic steps (``SolverOptions.warm_polish_move_m``).
    ``persistent``: the process-wide worker pool (``slot_solver.shared_pool``) instead of a new
    pool per call.  The callable's ``stats`` list receives each call's figures
    (``solve_schedule(stats=...)``)."""
    from isac_beamformer import slot_solver
    kw: dict = {} if gain_margin is None else dict(path_gain_margin=float(gain_margin))
    opts = options or slot_solver.SolverOptions(max_slot_iterations=SLOT_SCA_ITERATIONS,
                                                skip_move_m=float(skip_move_m),
                                                warm_polish_move_m=float(warm_polish_move_m), **kw)
    calls: list = []

    users = planning_users(scn)

    def beamform(positions: np.ndarray, warm_starts: Optional[Sequence[Any]] = None) -> list:
        positions = np.asarray(positions, dtype=float)
        if users is not None and len(positions) == len(users):
            # users that move: one world per slot (isac_beamformer.world_solve: runs of equal worlds
            # share a solve_schedule call, every other slot its own)
            from isac_beamformer.world_solve import solve_world_schedule
            from isac_common.slot_world import SlotWorld
            worlds = [SlotWorld(users=u, user_weights=scn.user_weights, targets=scn.targets,
                                gain_thresholds_w=scn.gain_thresholds_w) for u in users]
            return list(solve_world_schedule(scn, positions, worlds, warm_starts=warm_starts, workers=workers,
                                             options=opts))
        st: dict = {}
        pool = slot_solver.shared_pool(workers) if persistent and workers > 1 else None
        out = list(slot_solver.solve_schedule(scn, positions, warm_starts=warm_starts, workers=workers,
                                              options=opts, pool=pool, stats=st))
        calls.append(st)
        return out

    beamform.stats = calls      # type: ignore[attr-defined]
    return beamform


def select_per_slot(scn: Scenario, pos_grid: np.ndarray, weights: np.ndarray, new: Sequence[Any],
                    old: Optional[Sequence[Any]], gain_rel_tol: float = 1e-9,
                    gain_check: Optional[Sequence[int]] = None) -> tuple[list, int]:
    """Per slot, keep the new beams unless the previous ones give a higher slot-integrated weighted
    sum rate on the current trajectory while meeting the gain threshold (12) on the whole slot grid.

    SCA from a warm start can land in a worse local optimum than the beams in force; this makes the
    beamforming step of Algorithm 1 monotone in R_ave.  ``pos_grid`` (P, K+1, 2), ``weights`` (K+1,).
    ``gain_check``: indices into each slot grid where the gain must hold (default: all; P0 checks
    its waypoint only).  Returns (beams, number of slots where the old beams were kept).
    """
    if old is None:
        return list(new), 0
    th = np.asarray(scn.gain_thresholds_w, float)
    mask = th > 0
    users = planning_users(scn)
    out, kept = [], 0
    for n, (bn, bo) in enumerate(zip(new, old)):
        p = pos_grid[n]
        scn_n = with_slot_users(scn, users, n)   # slot n's users (users that move)

        def score(b):
            W = np.broadcast_to(b.w, (len(p),) + np.shape(b.w))
            G = np.broadcast_to(b.gd, (len(p),) + np.shape(b.gd))
            r = float(weights @ channel.weighted_sum_rate(p, W, G, scn_n))
            g = channel.beam_pattern_gains(p, W, G, scn_n)
            if gain_check is not None:
                g = g[list(gain_check)]
            ok = bool(np.all(g[:, mask] >= th[mask] * (1 - gain_rel_tol))) if np.any(mask) else True
            return r, ok

        rn, okn = score(bn)
        ro, oko = score(bo)
        if oko and (not okn or ro > rn):
            out.append(bo)
            kept += 1
        else:
            out.append(bn)
    return out, kept
