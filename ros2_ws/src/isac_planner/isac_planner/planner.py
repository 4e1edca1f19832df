"""The ``plan`` entry point and the dynamic schemes (P1, P2) of Algorithm 1.

Schemes are plugins (:mod:`isac_planner.schemes`: one spec per scheme, found by entry point);
:func:`plan` runs the Algorithm 1 scheme its spec builds.  The loop itself (beamforming, the
scheme's trajectory step, acceptance of the iterate, stop test, NaN guard) is
:func:`isac_planner.algorithm1.run`; a dynamic scheme's pieces are:

:class:`DynamicScheme` is the scheme of every spec with a vehicle model:

- variables: the controls (P, nu) of (39); initial controls from :func:`isac_planner.initial.initial_controls`;
- beam positions (``beam_position``): the slot's whole RK4 grid ('slot', default: slot-integrated
  beams), or one point p(tau_{n-1}) ('start', the paper), mid-slot ('mid') or p(tau_n) ('end');
- trajectory step: Algorithm 2 (+ polishing) of :func:`isac_planner.exact_penalty.solve_trajectory`
  for (P2.7) with the vehicle envelope, from the previous controls;
- evaluation: R_ave on the RK4 grid with the slot's beams held, feasibility = the acceptance test of
  :mod:`isac_planner.acceptance` (finer re-integration, every constraint at every fine point).

A plan that fails the acceptance test is returned with ``success=False``, status 3 and a message
naming each failed constraint, where and by how much; the planner node then publishes it with phase
``failed``.
"""
from __future__ import annotations

from typing import Any, Callable, Optional

import numpy as np

from isac_common.accel import blas_threads
from isac_common.scenario import Scenario, load_scenario
from isac_common.units import ratio_db
from uav_dynamics_sim import vehicle_models
from uav_dynamics_sim.integrate import rollout

from . import algorithm1, schemes
from .acceptance import Acceptance
from .algorithm1 import steps_per_slot
from .beams import Beamformer, library_beamformer
from .exact_penalty import ControlScaler, check_plan, solve_trajectory
from .initial import initial_controls
from .options import PlannerOptions
from .results import ConstraintReport, FineTrajectory, PlanResult, ProgressCallback, emit, status_and_message
from .trajectory import TrajectoryProblem

__all__ = ['plan', 'steps_per_slot', 'make_model', 'beam_positions', 'DynamicScheme']


def make_model(scn: Scenario, scheme: str) -> tuple[Any, np.ndarray]:
    """(model, initial state (38d)) of a scheme (its spec's vehicle model; SchemeError if it has none)."""
    return schemes.get(scheme).vehicle(scn)


def beam_positions(x: np.ndarray, P: int, K: int, where: str) -> np.ndarray:
    """Slot positions for the beamformer: p(tau_{n-1}) ('start'), the slot's mid point ('mid'),
    p(tau_n) ('end') -- (P, 2), the paper's single-point design -- or the slot's whole RK4 grid
    ('slot', (P, K + 1, 2)): slot-integrated beams, (12) at every grid point of the slot."""
    if where == 'slot':
        idx = np.arange(P)[:, None] * K + np.arange(K + 1)[None, :]
        return np.ascontiguousarray(x[idx, :2])
    off = {'start': 0, 'mid': K // 2, 'end': K}[where]
    return np.ascontiguousarray(x[np.arange(P) * K + off, :2])


def constraint_report(prob: TrajectoryProblem, u: np.ndarray, chk: Acceptance) -> ConstraintReport:
    """The acceptance test's outcome as the plan's constraint report."""
    kinds = {v.constraint for v in chk.violations}
    return ConstraintReport(
        max_speed=chk.max_speed, v_max=prob.vmax,
        min_gain_margin_db=float(ratio_db(chk.min_gain_ratio, 1.0)) if np.isfinite(chk.min_gain_ratio) else float('inf'),
        min_gain_margin_rel=chk.min_gain_ratio - 1.0, worst_gain_time_s=chk.worst_gain_t,
        terminal_error_m=chk.terminal_error, control_bound_ratio=chk.control_bound_ratio,
        start_error_m=float(np.linalg.norm(prob.x0[:2] - prob.scn.start)),
        speed_ok='speed' not in kinds and 'diverged' not in kinds, gain_ok='sensing' not in kinds and 'diverged' not in kinds,
        terminal_ok='terminal' not in kinds and 'diverged' not in kinds, controls_ok='controls' not in kinds,
        rotor_ok=('rotor' not in kinds and 'diverged' not in kinds) if prob.rotor else None,
        tilt_ok='tilt' not in kinds, discretisation_ok='discretisation' not in kinds,
        max_rotor_sq_hover=chk.max_rotor_sq_hover, min_rotor_sq_hover=chk.min_rotor_sq_hover,
        max_tilt_deg=chk.max_tilt_deg, max_deviation_m=chk.max_deviation_m, acceptance_step_s=chk.step_s,
        violation_texts=[v.text() for v in chk.violations])


def fine_trajectory(model: Any, x: np.ndarray, t: np.ndarray, u_of_point: np.ndarray) -> FineTrajectory:
    """Positions, velocities, accelerations (from the model h(x, u)) and attitude on the RK4 grid."""
    xdot = model.f(x, u_of_point)
    att = vehicle_models.spec_of(model).attitude(x)
    return FineTrajectory(t=t.copy(), position=x[:, :2].copy(), velocity=x[:, 2:4].copy(),
                          acceleration=xdot[:, 2:4].copy(), attitude=att, state=x.copy())


class DynamicScheme:
    """A scheme with a vehicle model (P1, P2, ...) for :func:`isac_planner.algorithm1.run`: controls
    as variables, Algorithm 2 as the step; ``scheme``: its spec or name."""

    gain_check = None

    def __init__(self, scn: Scenario, scheme: 'str | schemes.SchemeSpec', opts: PlannerOptions) -> None:
        spec = scheme if isinstance(scheme, schemes.SchemeSpec) else schemes.get(scheme)
        self.scn, self.name, self.opts = scn, spec.name, opts
        self.model, self.x0 = spec.vehicle(scn)
        self.P, self.K = scn.num_slots, steps_per_slot(scn)
        self.Ts = scn.slot_duration_s
        self.scaler = ControlScaler(self.model, opts, self.P)
        self._x_cache: dict = {}

    def _x(self, u: np.ndarray) -> np.ndarray:
        key = np.ascontiguousarray(u).tobytes()
        if key not in self._x_cache:
            self._x_cache.clear()
            self._x_cache[key] = rollout(self.model, self.x0, u, self.Ts, self.K).x
        return self._x_cache[key]

    def initial(self) -> tuple[np.ndarray, str]:
        return initial_controls(self.scn, self.model, self.x0, self.K, self.opts)

    def beam_positions(self, u: np.ndarray) -> np.ndarray:
        return beam_positions(self._x(u), self.P, self.K, self.opts.beam_position)

    def slot_grids(self, u: np.ndarray) -> np.ndarray:
        x = self._x(u)
        return x[(np.arange(self.P)[:, None] * self.K + np.arange(self.K + 1)[None, :]), :2]

    def problem(self, beams: list) -> TrajectoryProblem:
        return TrajectoryProblem(self.scn, self.model, self.x0, beams, self.K, self.opts.penalty,
                                 rotor_margin=self.opts.rotor_margin, gain_margin=self.opts.gain_margin,
                                 envelope=self.opts.envelope(self.model.params))

    def evaluate(self, prob: TrajectoryProblem, u: np.ndarray) -> tuple[bool, float, float]:
        chk = check_plan(prob, u, self.opts, self.scaler, prob.beams)
        return chk.ok, prob.evaluate(u, sensitivities=False).avg_rate, chk.max_violation

    def step(self, prob: TrajectoryProblem, u: np.ndarray, progress: Callable[..., None],
             beams: list) -> tuple[np.ndarray, str]:
        def on_iter(phase, inner, uu, mu, _chk):
            # values only: SLSQP's callback point was last evaluated by its line search (a value-only
            # evaluation, reused from the cache); evaluate() missed it and recomputed the rollout and
            # the channel gradients (measured: 17 % of a paper P2 trajectory step's CPU)
            ev = prob.evaluate_values(uu)
            progress(phase, inner, ev.avg_rate, mu, prob.violation_summary(ev)['max_violation'])

        sol = solve_trajectory(prob, u, self.opts, on_iter, beams)
        return sol.controls, sol.message

    def result(self, out: algorithm1.Outcome, on_progress: Optional[ProgressCallback]) -> PlanResult:
        best = out.best
        prob, u = best.prob, np.asarray(best.data)
        chk = check_plan(prob, u, self.opts, self.scaler, best.beams)
        rep = constraint_report(prob, u, chk)
        ro = rollout(self.model, self.x0, u, self.Ts, self.K)
        u_pt = np.vstack([u[ro.slot_of_step], u[-1:]])
        traj = fine_trajectory(self.model, ro.x, ro.t, u_pt)
        status, msg = status_and_message(out.status, rep, out.nit, self.opts.max_outer_iterations)
        return PlanResult(status=status, success=rep.feasible, message=msg, nit=out.nit, scheme=self.name,
                          model=self.model.name, controls=u.copy(), slot_times=ro.slot_times.copy(),
                          initial_state=self.x0.copy(), trajectory=traj, beams=list(best.beams),
                          avg_rate=float(best.rate), avg_rate_history=out.history, timings=out.timings,
                          constraints=rep, waypoints=ro.x_slot_boundaries[:, :2].copy(),
                          info=dict(log=out.log, steps_per_slot=self.K,
                                    violations=[v for v in chk.violations]))


def plan(scenario: Scenario | str, scheme: str = schemes.DEFAULT_SCHEME, options: Optional[PlannerOptions] = None,
         beamform: Optional[Beamformer] = None, on_progress: Optional[ProgressCallback] = None) -> PlanResult:
    """Plan the mission of ``scenario`` with the scheme named ``scheme`` (Algorithm 1; the schemes:
    :func:`isac_planner.schemes.names`, an unknown name is a :class:`~isac_planner.schemes.SchemeError`).

    ``beamform(positions (P, 2), warm_starts) -> list of slot results`` (default: the
    ``isac_beamformer.slot_solver`` library); ``on_progress(PlannerProgress)`` is called at every
    outer and inner iteration.  Deterministic: the same inputs give the same plan, bit for bit.
    Runs with one OpenBLAS thread (:class:`isac_common.accel.blas_threads`: the dense linear
    algebra of the initial fit is 10-75x faster so on a shared 2-core machine).
    """
    scn = load_scenario(scenario) if isinstance(scenario, str) else scenario
    spec = schemes.get(scheme)
    opts = options or PlannerOptions()
    bf = beamform or library_beamformer(scn, opts.beamform_workers, gain_margin=opts.gain_margin,
                                        skip_move_m=opts.beam_skip_move_m,
                                        warm_polish_move_m=opts.beam_warm_polish_move_m)
    sch = spec.build(scn, opts)
    with blas_threads(1):      # busy-waiting OpenBLAS threads on shared cores: isac_common.accel
        out = algorithm1.run(sch, scn, opts, bf, on_progress)
        res = sch.result(out, on_progress)
    emit(on_progress, scheme=scheme, phase='done', outer=res.nit, inner=0, avg_rate=res.avg_rate, penalty=0.0,
         max_constraint_violation=0.0 if res.success else 1.0, elapsed_s=out.timings['total_s'],
         converged=out.converged, message=res.message)
    return res
