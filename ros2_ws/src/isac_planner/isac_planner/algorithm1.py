"""Algorithm 1 (alternating beamforming (P2.2) / trajectory step), written once for every scheme.

A scheme (built by its spec, :mod:`isac_planner.schemes`: P1/P2 as
:class:`isac_planner.planner.DynamicScheme`, P0 in :mod:`isac_planner.schemes.p0`) supplies its
variables and its trajectory step through the :class:`Scheme` interface; this loop owns what is common:

1. beamforming at the scheme's slot positions with the previous beams as warm start, per slot kept
   only where they do not lower the slot's integrated rate (:func:`isac_planner.beams.select_per_slot`);
2. the scheme's trajectory step from the previous variables, for the new beams;
3. acceptance of the iterate: the better of (new trajectory, new beams) and (old trajectory, new
   beams) - feasible beats infeasible, then higher R_ave; it replaces the best iterate only if it is
   at least as good, otherwise the loop stops (status 2) and keeps the best;
4. stop when the relative gain (R^(v) - R^(v-1)) / R^(v-1) < ``rel_gain_tol`` (or the absolute gain
   < ``abs_gain_tol``, the paper's Gamma^th), or at ``max_outer_iterations`` (status 1).

NaN guard (here only): an iterate with a non-finite rate or violation (a diverged rollout) is
infeasible with rate -inf, so it never becomes the best iterate and never feeds the beamformer.
Deterministic: no randomness, no time-based decision (timings are only reported).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Protocol

import numpy as np

from isac_common.scenario import Scenario

from .beams import Beamformer, select_per_slot
from .options import PlannerOptions
from .results import ProgressCallback, emit
from .trajectory import trapezoid_weights


def steps_per_slot(scn: Scenario) -> int:
    """RK4 steps per slot: slot duration / the vehicle's integration step, exactly."""
    h = float(scn.vehicle_params().integration_step_s)
    k = int(round(scn.slot_duration_s / h))
    if k < 1 or abs(k * h - scn.slot_duration_s) > 1e-9 * scn.slot_duration_s:
        raise ValueError(f'slot duration {scn.slot_duration_s} s is not a multiple of the RK4 step {h} s')
    return k


@dataclass
class Iterate:
    """One candidate of Algorithm 1: the scheme's variables with the beams they were evaluated for."""

    feasible: bool
    rate: float
    violation: float
    data: Any           # the scheme's variables (controls (P, nu), or P0's waypoints (P+1, 2))
    beams: list
    prob: Any           # the scheme's problem for these beams

    @classmethod
    def make(cls, ev: tuple, data: Any, beams: list, prob: Any) -> 'Iterate':
        feasible, rate, violation = ev
        if not (math.isfinite(rate) and math.isfinite(violation)):
            feasible, rate = False, -math.inf   # the NaN guard
        return cls(bool(feasible), float(rate), float(violation), data, beams, prob)

    def key(self) -> tuple:
        return (self.feasible, self.rate)


class Scheme(Protocol):
    """What a scheme supplies to :func:`run`."""

    name: str
    gain_check: Optional[list]          # slot-grid indices where select_per_slot checks the gains

    def initial(self) -> tuple[Any, str]:
        """Initial variables and a log line."""

    def beam_positions(self, data: Any) -> np.ndarray:
        """(P, 2) positions at which the beamformer designs each slot's beams."""

    def slot_grids(self, data: Any) -> np.ndarray:
        """(P, K+1, 2) positions on each slot's grid (for the per-slot beam selection)."""

    def problem(self, beams: list) -> Any:
        """The trajectory problem for a beam schedule."""

    def evaluate(self, prob: Any, data: Any) -> tuple[bool, float, float]:
        """(feasible, R_ave, violation) of variables ``data`` for ``prob``."""

    def step(self, prob: Any, data: Any, progress: Callable[..., None], beams: list) -> tuple[Any, str]:
        """The trajectory step: new variables and a log line."""


@dataclass
class Outcome:
    best: Iterate
    history: list
    log: list
    status: int          # 0 converged, 1 iteration cap, 2 a step would lower R_ave or end infeasible
    nit: int
    converged: bool
    timings: dict = field(default_factory=dict)


def gain_small(r_new: float, r_old: float, opts: PlannerOptions) -> bool:
    """The stop test of Algorithm 1 on the R_ave gain of one outer iteration."""
    d = r_new - r_old
    if opts.abs_gain_tol is not None and d < opts.abs_gain_tol:
        return True
    if opts.rel_gain_tol is not None and d < opts.rel_gain_tol * max(abs(r_old), 1e-12):
        return True
    return False


def better(cand: Iterate, best: Optional[Iterate]) -> bool:
    """(feasible, rate) ordering: feasible first, then higher R_ave; a diverged iterate never wins."""
    if not math.isfinite(cand.rate):
        return False
    if best is None:
        return True
    return cand.key() >= best.key()


def run(scheme: Scheme, scn: Scenario, opts: PlannerOptions, beamform: Beamformer,
        on_progress: Optional[ProgressCallback]) -> Outcome:
    """Algorithm 1 for ``scheme``."""
    t_start = time.perf_counter()
    el = lambda: time.perf_counter() - t_start  # noqa: E731
    P = scn.num_slots
    K = steps_per_slot(scn)
    timings = dict(init_s=0.0, beamforming_s=0.0, trajectory_s=0.0)
    t0 = time.perf_counter()
    data, init_msg = scheme.initial()
    timings['init_s'] = time.perf_counter() - t0
    emit(on_progress, scheme=scheme.name, phase='init', outer=0, inner=0, avg_rate=0.0, penalty=0.0,
         max_constraint_violation=float(np.linalg.norm(scheme.slot_grids(data)[-1, -1] - scn.goal)),
         elapsed_s=el(), message=init_msg)
    w_slot = trapezoid_weights(K + 1, scn.slot_duration_s / K)
    beams: Optional[list] = None
    best: Optional[Iterate] = None
    history: list[float] = []
    log: list[str] = [init_msg]
    status, converged, nit = 1, False, 0
    for v in range(1, opts.max_outer_iterations + 1):
        nit = v
        # --- beamforming (P2.2) at the current trajectory
        t0 = time.perf_counter()
        pos = scheme.beam_positions(data)
        if not np.all(np.isfinite(pos)):
            raise RuntimeError('non-finite beam positions (a diverged iterate reached the beamformer)')
        new = beamform(pos, beams)
        if len(new) != P:
            raise RuntimeError(f'beamformer returned {len(new)} slots for {P}')
        bad = [i for i, b in enumerate(new) if getattr(b, 'status', 'optimal') != 'optimal']
        new, kept = select_per_slot(scn, scheme.slot_grids(data), w_slot, new, beams, opts.gain_rel_tol,
                                    gain_check=scheme.gain_check)
        timings['beamforming_s'] += time.perf_counter() - t0
        prob = scheme.problem(new)
        it_bf = Iterate.make(scheme.evaluate(prob, data), data, new, prob)
        note = f'outer {v}: beamforming R_ave {it_bf.rate:.6g}'
        if kept:
            note += f' ({kept} slots kept their previous beams: higher slot rate)'
        if bad:
            note += f'; beamformer status not optimal at slots {bad[:10]}'
        emit(on_progress, scheme=scheme.name, phase='beamforming', outer=v, inner=0, avg_rate=it_bf.rate,
             penalty=0.0, max_constraint_violation=it_bf.violation, elapsed_s=el(), message=note)

        # --- the scheme's trajectory step
        t0 = time.perf_counter()

        def progress(phase: str, inner: int, rate: float, mu: float, violation: float, _v: int = v) -> None:
            emit(on_progress, scheme=scheme.name, phase=phase, outer=_v, inner=inner, avg_rate=rate,
                 penalty=float(mu), max_constraint_violation=violation, elapsed_s=el())

        data_new, step_msg = scheme.step(prob, data, progress, new)
        timings['trajectory_s'] += time.perf_counter() - t0
        it_tr = Iterate.make(scheme.evaluate(prob, data_new), data_new, new, prob)
        log.append(f'{note}; trajectory R_ave {it_tr.rate:.6g} ({step_msg})')
        # the beamforming-only iterate (old trajectory, new beams) is a candidate too
        cand = it_tr if it_tr.key() >= it_bf.key() else it_bf
        prev = best
        if best is None or better(cand, best):
            best = cand
            history.append(cand.rate)
        else:
            status = 2
            # worse in the (feasible, R_ave) order: say which (an infeasible step may have a higher R_ave)
            why = (f'ended infeasible (R_ave {cand.rate:.6g}, violation {cand.violation:.3g})'
                   if best.feasible and not cand.feasible else
                   f'would lower R_ave from {best.rate:.6g} to {cand.rate:.6g}')
            log.append(f'outer {v}: the step {why}; kept the better iterate (R_ave {best.rate:.6g})')
            emit(on_progress, scheme=scheme.name, phase='trajectory', outer=v, inner=0, avg_rate=best.rate,
                 penalty=0.0, max_constraint_violation=best.violation, elapsed_s=el(),
                 message=f'step {why}: kept the better iterate')
            break
        data, beams = best.data, best.beams
        if prev is not None and prev.feasible == best.feasible and gain_small(best.rate, prev.rate, opts):
            converged, status = True, 0
            break
    assert best is not None
    timings['total_s'] = el()
    return Outcome(best=best, history=history, log=log, status=status, nit=nit, converged=converged,
                   timings=timings)
