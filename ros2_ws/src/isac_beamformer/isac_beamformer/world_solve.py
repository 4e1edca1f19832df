"""(P2.2n) in a world that changes (issue 26): the slot solver run on each slot's own users and
sensing points (:class:`isac_common.slot_world.SlotWorld`), through its public ``solve_slot`` /
``solve_schedule`` on the slot's Scenario (present users only; the results mapped back to all M
users by :func:`isac_common.slot_world.expand_result`).

A slot whose world is the scenario's own is solved exactly as before (the same call on the same
Scenario: bit-identical).  Consecutive slots sharing one world are one ``solve_schedule`` call
(its worker processes and warm-start chaining); a world that changes every slot (moving users)
makes each slot its own call, solved in this process one after the other (no worker processes:
solve_schedule takes one Scenario per call), each warm-started from the previous slot's solution
where solve_schedule would chain them (inside a chunk of CHUNK slots counted from slot 0; a run of
equal worlds is chunked from its own first slot).
"""
from __future__ import annotations

import inspect
from typing import Any, Callable, Sequence

import numpy as np

from isac_beamformer import slot_solver
from isac_common.scenario import Scenario
from isac_common.slot_world import SlotWorld, expand_result, is_scenario_world, restrict_beams, slot_scenario


def solve_world_slot(scn: Scenario, world: SlotWorld | None, position: np.ndarray, warm_start: Any = None,
                     options: slot_solver.SolverOptions | None = None) -> slot_solver.SlotResult:
    """``slot_solver.solve_slot`` at ``position`` ((2,) or a slot path (K, 2)) in the slot's world
    (None or the scenario's own: the paper's problem, unchanged)."""
    if world is None or is_scenario_world(scn, world):
        return slot_solver.solve_slot(scn, position, warm_start=warm_start, options=options)
    sub, idx = slot_scenario(scn, world)
    res = slot_solver.solve_slot(sub, position, warm_start=restrict_beams(warm_start, world.present),
                                 options=options)
    return expand_result(res, idx, scn.num_users, world.targets.shape[0])


# solve_schedule's chunks: slots n and n + 1 are chained unless n + 1 starts a chunk
CHUNK = int(inspect.signature(slot_solver.solve_schedule).parameters['chunk_size'].default)


def _runs(worlds: Sequence[SlotWorld]) -> list[tuple[int, int]]:
    """[start, end) of the runs of consecutive slots with the same world."""
    out, start = [], 0
    for i in range(1, len(worlds) + 1):
        if i == len(worlds) or not worlds[i].same_as(worlds[start]):
            out.append((start, i))
            start = i
    return out


def solve_world_schedule(scn: Scenario, positions: np.ndarray, worlds: Sequence[SlotWorld] | None = None,
                         warm_starts: Sequence[Any] | None = None, workers: int = 2,
                         options: slot_solver.SolverOptions | None = None,
                         should_stop: Callable[[], bool] | None = None) -> list[slot_solver.SlotResult]:
    """``slot_solver.solve_schedule`` with one world per slot (``worlds``: None = the scenario's
    in every slot, the unchanged call).  ``positions`` (P, 2) or slot paths (P, K, 2).  Raises
    ``slot_solver.SolveCancelled`` when ``should_stop()`` says so (checked between runs too)."""
    if worlds is None:
        return slot_solver.solve_schedule(scn, positions, warm_starts=warm_starts, workers=workers,
                                          options=options, should_stop=should_stop)
    pos = np.asarray(positions, float)
    if len(worlds) != len(pos):
        raise ValueError(f'{len(worlds)} worlds for {len(pos)} slots')
    warms = list(warm_starts) if warm_starts is not None else [None] * len(pos)
    out: list[slot_solver.SlotResult] = []
    for a, b in _runs(worlds):
        if should_stop is not None and should_stop():
            raise slot_solver.SolveCancelled('solve cancelled')
        world = worlds[a]
        run_warms = list(warms[a:b])
        if run_warms[0] is None and a % CHUNK and out and out[-1].ok:
            run_warms[0] = out[-1]       # the chaining solve_schedule does inside a chunk
        if is_scenario_world(scn, world):
            out += slot_solver.solve_schedule(scn, pos[a:b], warm_starts=run_warms, workers=workers,
                                              options=options, should_stop=should_stop)
            continue
        sub, idx = slot_scenario(scn, world)
        res = slot_solver.solve_schedule(sub, pos[a:b], warm_starts=[restrict_beams(w, world.present)
                                                                      for w in run_warms],
                                         workers=workers, options=options, should_stop=should_stop)
        out += [expand_result(r, idx, scn.num_users, world.targets.shape[0]) for r in res]
    return out
