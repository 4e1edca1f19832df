"""Algorithm 1 (alternating beamforming (P2.2) / trajectory (P2.7)) and the ``plan`` entry point.

Schemes: 'P2' (6-DoF model (36), controls (34)), 'P1' (3-DoF model (13), controls (chi, delta)),
'P0' (model-free benchmark of [15], :mod:`isac_planner.p0`).

Algorithm 1 as implemented:
0. initial trajectory: :func:`isac_planner.initial.initial_controls` (documented there);
1. loop v = 1, 2, ...: beamforming at the slot positions (``beam_position``: p(tau_{n-1}) or mid-slot)
   with the previous beams as warm start, per-slot kept only where they do not lower the slot's
   integrated rate (:func:`isac_planner.beams.select_per_slot`); then the trajectory subproblem
   (Algorithm 2, :func:`isac_planner.sqp.solve_trajectory`) from the previous controls;
2. stop when the relative gain (R^(v) - R^(v-1)) / R^(v-1) < ``rel_gain_tol`` (or the absolute gain
   < ``abs_gain_tol``, the paper's Gamma^th), or at ``max_outer_iterations``.
R_ave is the planned time-average weighted sum rate on the RK4 grid with the slot's beams held.  An
iterate is accepted only if it is at least as good as the best so far (feasible beats infeasible,
then higher R_ave); otherwise the better iterate is kept, the loop stops and the status says so.
"""
from __future__ import annotations

import time
from typing import Any, Optional

import numpy as np

from isac_common.scenario import Scenario, load_scenario
from isac_common.units import ratio_db
from uav_dynamics_sim.integrate import rollout
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel

from .beams import Beamformer, library_beamformer, select_per_slot
from .initial import initial_controls
from .options import PlannerOptions
from .results import ConstraintReport, FineTrajectory, PlanResult, ProgressCallback, emit, status_and_message
from .sqp import ControlScaler, check_plan, solve_trajectory
from .trajectory import TrajectoryProblem, trapezoid_weights

SCHEMES = ('P0', 'P1', 'P2')


def steps_per_slot(scn: Scenario) -> int:
    """RK4 steps per slot: slot duration / the vehicle's integration step (0.01 s), exactly."""
    h = float(scn.vehicle_params().integration_step_s)
    k = int(round(scn.slot_duration_s / h))
    if k < 1 or abs(k * h - scn.slot_duration_s) > 1e-9 * scn.slot_duration_s:
        raise ValueError(f'slot duration {scn.slot_duration_s} s is not a multiple of the RK4 step {h} s')
    return k


def make_model(scn: Scenario, scheme: str) -> tuple[Any, np.ndarray]:
    """(model, initial state (38d)) of a scheme."""
    if scheme == 'P2':
        return SixDofModel(scn.vehicle_params()), np.asarray(scn.initial_state_6dof, float)
    if scheme == 'P1':
        return ThreeDofModel(scn.vehicle_params()), np.asarray(scn.initial_state_3dof, float)
    raise ValueError(f'scheme {scheme!r} has no dynamic model')


def beam_positions(x: np.ndarray, P: int, K: int, where: str) -> np.ndarray:
    """Slot positions for the beamformer: p(tau_{n-1}) ('start') or the slot's mid point."""
    off = 0 if where == 'start' else K // 2
    return np.ascontiguousarray(x[np.arange(P) * K + off, :2])


def constraint_report(prob: TrajectoryProblem, u: np.ndarray, opts: PlannerOptions,
                      scaler: ControlScaler) -> ConstraintReport:
    """Constraint report of a dynamic plan over every grid point with the planned beams."""
    ev = prob.evaluate(u, sensitivities=False)
    chk = check_plan(prob, u, opts, scaler)
    model = prob.model
    if model.name == '6dof':
        ratio = float(np.max(np.abs(u) / np.asarray(model.control_upper)))
        feas = model.control_feasibility(ev.x[:-1], u[ev.ro.slot_of_step])
        rotor_ok = bool(np.all(feas.rotor_speeds_squared >= 0))
    else:
        ratio = float(np.max(u[:, 0]) / model.control_upper[0])
        rotor_ok = None
    return ConstraintReport(
        max_speed=chk.max_speed, v_max=prob.vmax,
        min_gain_margin_db=float(ratio_db(chk.min_gain_ratio, 1.0)),
        min_gain_margin_rel=chk.min_gain_ratio - 1.0, worst_gain_time_s=chk.worst_gain_t,
        terminal_error_m=chk.terminal_error, control_bound_ratio=ratio,
        start_error_m=float(np.linalg.norm(ev.x[0, :2] - prob.scn.start)),
        speed_ok=chk.max_speed <= prob.vmax + opts.speed_tol,
        gain_ok=chk.min_gain_ratio >= 1.0 - opts.gain_rel_tol,
        terminal_ok=chk.terminal_error <= opts.terminal_tol_m, controls_ok=chk.controls_ok,
        rotor_speeds_real=rotor_ok)


def fine_trajectory(model: Any, x: np.ndarray, t: np.ndarray, u_of_point: np.ndarray) -> FineTrajectory:
    """Positions, velocities, accelerations (from the model h(x, u)) and attitude on the RK4 grid."""
    xdot = model.f(x, u_of_point)
    att = x[:, 4:7].copy() if model.name == '6dof' else np.zeros((len(x), 3))
    return FineTrajectory(t=t.copy(), position=x[:, :2].copy(), velocity=x[:, 2:4].copy(),
                          acceleration=xdot[:, 2:4].copy(), attitude=att, state=x.copy())


def _better(cand: tuple, best: Optional[tuple]) -> bool:
    """(feasible, rate) ordering: feasible first, then higher R_ave."""
    if not np.isfinite(cand[1]):
        return False   # a diverged iterate is never an improvement
    if best is None:
        return True
    if cand[0] != best[0]:
        return bool(cand[0])
    return cand[1] >= best[1]


def _gain_small(r_new: float, r_old: float, opts: PlannerOptions) -> bool:
    d = r_new - r_old
    if opts.abs_gain_tol is not None and d < opts.abs_gain_tol:
        return True
    if opts.rel_gain_tol is not None and d < opts.rel_gain_tol * max(abs(r_old), 1e-12):
        return True
    return False


def _plan_dynamic(scn: Scenario, scheme: str, opts: PlannerOptions, beamform: Beamformer,
                  on_progress: Optional[ProgressCallback]) -> PlanResult:
    t_start = time.perf_counter()
    model, x0 = make_model(scn, scheme)
    P, K = scn.num_slots, steps_per_slot(scn)
    Ts = scn.slot_duration_s
    scaler = ControlScaler(model, opts, P)
    timings = dict(init_s=0.0, beamforming_s=0.0, trajectory_s=0.0)
    el = lambda: time.perf_counter() - t_start  # noqa: E731

    t0 = time.perf_counter()
    u, init_msg = initial_controls(scn, model, x0, K, opts)
    timings['init_s'] = time.perf_counter() - t0
    x = rollout(model, x0, u, Ts, K).x
    emit(on_progress, scheme=scheme, phase='init', outer=0, inner=0, avg_rate=0.0, penalty=0.0,
         max_constraint_violation=float(np.linalg.norm(x[-1, :2] - scn.goal)), elapsed_s=el(),
         message=init_msg)

    w_slot = trapezoid_weights(K + 1, Ts / K)
    beams: Optional[list] = None
    best: Optional[dict] = None
    history: list[float] = []
    msgs: list[str] = [init_msg]
    status, converged, nit = 1, False, 0
    for v in range(1, opts.max_outer_iterations + 1):
        nit = v
        # --- step 2: beamforming (P2.2) at the current trajectory
        t0 = time.perf_counter()
        pos = beam_positions(x, P, K, opts.beam_position)
        new = beamform(pos, beams)
        if len(new) != P:
            raise RuntimeError(f'beamformer returned {len(new)} slots for {P}')
        bad = [i for i, b in enumerate(new) if getattr(b, 'status', 'optimal') not in ('optimal',)]
        grid = x[(np.arange(P)[:, None] * K + np.arange(K + 1)[None, :]), :2]
        new, kept = select_per_slot(scn, grid, w_slot, new, beams, opts.gain_rel_tol)
        timings['beamforming_s'] += time.perf_counter() - t0
        prob = TrajectoryProblem(scn, model, x0, new, K, opts.penalty)
        chk_bf = check_plan(prob, u, opts, scaler)
        r_bf = prob.evaluate(u, sensitivities=False).avg_rate
        note = f'outer {v}: beamforming R_ave {r_bf:.6g}'
        if kept:
            note += f' ({kept} slots kept their previous beams: higher slot rate)'
        if bad:
            note += f'; beamformer status not optimal at slots {bad[:10]}'
        emit(on_progress, scheme=scheme, phase='beamforming', outer=v, inner=0, avg_rate=r_bf, penalty=0.0,
             max_constraint_violation=chk_bf.max_violation, elapsed_s=el(), message=note)

        # --- step 3: trajectory subproblem (Algorithm 2)
        t0 = time.perf_counter()

        def progress(phase, inner, uu, mu, _chk, _v=v, _prob=prob):
            ev = _prob.evaluate(uu, sensitivities=False)
            s = _prob.violation_summary(ev)
            emit(on_progress, scheme=scheme, phase=phase, outer=_v, inner=inner, avg_rate=ev.avg_rate,
                 penalty=float(mu), max_constraint_violation=s['max_violation'], elapsed_s=el())

        sol = solve_trajectory(prob, u, opts, progress)
        timings['trajectory_s'] += time.perf_counter() - t0
        note += f'; trajectory R_ave {sol.avg_rate:.6g} ({sol.message})'
        msgs.append(note)
        cand = dict(feasible=sol.feasible, rate=sol.avg_rate, u=sol.controls, beams=new, prob=prob)
        # the beamforming-only iterate (old trajectory, new beams) is a candidate too
        cands = [cand, dict(feasible=chk_bf.ok, rate=r_bf, u=u, beams=new, prob=prob)]
        cand = max(cands, key=lambda c: (c['feasible'], np.nan_to_num(c['rate'], nan=-np.inf)))
        prev = best
        if best is None or _better((cand['feasible'], cand['rate']), (best['feasible'], best['rate'])):
            best = cand
            history.append(cand['rate'])
        else:
            status = 2
            msgs.append(f'outer {v}: R_ave would drop from {best["rate"]:.6g} to {cand["rate"]:.6g}; '
                        'kept the better iterate')
            emit(on_progress, scheme=scheme, phase='trajectory', outer=v, inner=0, avg_rate=best['rate'],
                 penalty=0.0, max_constraint_violation=0.0, elapsed_s=el(),
                 message='step would lower R_ave: kept the better iterate')
            break
        u, beams = best['u'], best['beams']
        x = rollout(model, x0, u, Ts, K).x
        if prev is not None and prev['feasible'] == best['feasible'] and _gain_small(best['rate'], prev['rate'], opts):
            converged, status = True, 0
            break
    prob = best['prob']
    u = best['u']
    rep = constraint_report(prob, u, opts, scaler)
    ro = rollout(model, x0, u, Ts, K)
    u_pt = np.vstack([u[ro.slot_of_step], u[-1:]])
    traj = fine_trajectory(model, ro.x, ro.t, u_pt)
    status, msg = status_and_message(status, rep, nit, opts.max_outer_iterations)
    if rep.rotor_speeds_real is False:
        # (41) holds, but some xi_i^2 < 0: the plant model floors those rotor speeds (not a (P2) constraint)
        msg += '; warning: rotor speeds not real (xi_i^2 < 0) at some grid points'
    timings['total_s'] = time.perf_counter() - t_start
    res = PlanResult(status=status, success=rep.feasible, message=msg, nit=nit, scheme=scheme,
                     model=model.name, controls=u.copy(), slot_times=ro.slot_times.copy(),
                     initial_state=x0.copy(), trajectory=traj, beams=list(best['beams']),
                     avg_rate=float(best['rate']), avg_rate_history=history, timings=timings,
                     constraints=rep, waypoints=ro.x_slot_boundaries[:, :2].copy(),
                     info=dict(log=msgs, steps_per_slot=K))
    emit(on_progress, scheme=scheme, phase='done', outer=nit, inner=0, avg_rate=res.avg_rate, penalty=0.0,
         max_constraint_violation=0.0 if rep.feasible else 1.0, elapsed_s=el(), converged=converged,
         message=msg)
    return res


def plan(scenario: Scenario | str, scheme: str = 'P2', options: Optional[PlannerOptions] = None,
         beamform: Optional[Beamformer] = None, on_progress: Optional[ProgressCallback] = None) -> PlanResult:
    """Plan the mission of ``scenario`` with ``scheme`` in {'P0', 'P1', 'P2'} (Algorithm 1).

    ``beamform(positions (P, 2), warm_starts) -> list of slot results`` (default: the
    ``isac_beamformer.slot_solver`` library); ``on_progress(PlannerProgress)`` is called at every
    outer and inner iteration.  Deterministic for a given input (no randomness; SLSQP and the
    beamformer are deterministic).
    """
    scn = load_scenario(scenario) if isinstance(scenario, str) else scenario
    if scheme not in SCHEMES:
        raise ValueError(f'scheme must be one of {SCHEMES}, got {scheme!r}')
    opts = options or PlannerOptions()
    bf = beamform or library_beamformer(scn, opts.beamform_workers)
    if scheme == 'P0':
        from .p0 import plan_p0
        return plan_p0(scn, opts, bf, on_progress)
    return _plan_dynamic(scn, scheme, opts, bf, on_progress)
