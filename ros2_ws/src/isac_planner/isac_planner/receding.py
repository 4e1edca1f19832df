"""Receding-horizon replanning of a dynamic plan (P1 / P2) from a measured state (no rclpy).

The plan in force covers slots ``first_slot .. P-1`` from a state at tau_first (revision 0: the
whole mission from x_hat_0 of (38d)).  A replan for the slot boundary tau_f (f > first_slot of the
plan in force) solves the *window problem* on the H_w = min(H, P - f) slots f .. f + H_w - 1:

- the rate objective Q of (P2.7) over the window (the time average of (11) on the window's RK4
  grid with the window's beams held), from the predicted state x(tau_f) instead of x_hat_0;
- the same constraints as the mission's: (38b) V_max, (38c) the gains (12) with the plan in force's
  beams of the window's slots, the box (41) and (P2) the vehicle envelope of
  :mod:`isac_planner.trajectory`, in the same exact penalty (43)-(49) and polishing step
  (:func:`isac_planner.exact_penalty.solve_trajectory`: one optimiser for the mission and the window);
- a terminal condition that keeps the rest of the mission feasible: when the window reaches the
  end of the mission (f + H_w = P) it is (38e), p(T) = p_F; otherwise the window rejoins the
  *nominal* plan (revision 0) at the window's end: p(tau_{f+H_w}) = p_nom(tau_{f+H_w}) as the
  terminal term of (45).  With ``rejoin_velocity`` (default) Omega also carries the squared
  velocity mismatch |v - v_nom|^2 / ``velocity_scale_mps``^2 at the window's end (at T too: the
  nominal plan's final velocity), so that the plan's tail (the nominal controls from there on)
  starts close to the nominal state and a short last window does not end in a dash.  The acceptance test checks the position part
  (``terminal_tol_m``) as it does (38e).

Disturbance (beyond the paper): the window's model may carry a constant external horizontal
acceleration a_ext (``external_accel``; the wind force / mass estimated from the odometry by
:func:`estimate_external_accel`), on the translational rows of (13) / (36)
(``uav_dynamics_sim._equations.P_AX_EXT``): the window plan then knows the wind it flies in.  The
plan in force's controls are first carried over to it (:func:`compensate_controls`, 3-DoF: the
same acceleration of (13) under the new a_ext), so the warm start and the tail fly the same path
under the estimated wind.  None (default): the nominal model, bit-identical to a plan without it.

Warm start: the plan in force's controls of the window's slots (the plan shifted by f - first_slot);
cold start: the initial trajectory of :mod:`isac_planner.initial` for the window.  The new plan in
force is the window's controls followed by the plan in force's tail (slots f + H_w .. P-1), from
the predicted state; its beams are the plan in force's (the beamformer serves them).  It becomes
the plan in force only if that whole remainder can be flown (:func:`remainder_violation`: V_max,
the rotor envelope, ending near p_F); otherwise the replan is refused (status 3) and the old plan
stays in force.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from isac_common.accel import blas_threads
from isac_common.scenario import Scenario
from uav_dynamics_sim.integrate import rk4_step, rollout

from .algorithm1 import steps_per_slot
from .exact_penalty import ControlScaler, check_plan, solve_trajectory
from .initial import initial_controls
from .options import PenaltyOptions, PlannerOptions
from .trajectory import TrajectoryProblem

__all__ = ['PlanInForce', 'WindowProblem', 'WindowResult', 'initial_plan_in_force', 'predict_state', 'predict_tracking',
           'estimate_external_accel', 'compensate_controls', 'window_problem', 'window_options', 'replan_window',
           'revision_result']


@dataclass
class PlanInForce:
    """The plan the vehicle flies from slot ``first_slot`` on (revision 0: the whole mission).

    ``controls`` (P - first_slot, nu) for slots first_slot .. P-1, ``x0`` the state at
    tau_first, ``beams`` the per-slot results of those slots (``.w``, ``.gd``)."""

    scheme: str
    revision: int
    first_slot: int
    x0: np.ndarray
    controls: np.ndarray
    beams: list
    external_accel: Optional[np.ndarray] = None     # a_ext (x, y) [m/s^2] it was planned with (None: none)

    def model_of(self, model: Any) -> Any:
        """``model`` with this plan's external acceleration (``model`` itself when it has none)."""
        return model if self.external_accel is None else model.with_external_accel(self.external_accel)

    def slot_controls(self, slot: int) -> np.ndarray:
        """The control (39) of absolute slot ``slot`` (clamped to the slots this plan covers)."""
        i = min(max(slot - self.first_slot, 0), len(self.controls) - 1)
        return self.controls[i]

    def boundary_states(self, model: Any, Ts: float, K: int) -> np.ndarray:
        """States (P - first_slot + 1, nx) at the slot boundaries tau_first .. tau_P (RK4 grid; the
        model with this plan's external acceleration)."""
        return rollout(self.model_of(model), self.x0, self.controls, Ts, K).x[::K]


def initial_plan_in_force(res: Any) -> PlanInForce:
    """Revision 0 from a :class:`isac_planner.results.PlanResult` of P1 / P2."""
    if res.model not in ('3dof', '6dof'):
        raise ValueError(f'receding-horizon replanning needs a dynamic plan (P1/P2), not model {res.model!r}')
    return PlanInForce(scheme=res.scheme, revision=0, first_slot=0, x0=np.asarray(res.initial_state, float).copy(),
                       controls=np.asarray(res.controls, float).copy(), beams=list(res.beams))


def predict_state(model: Any, x: np.ndarray, u: np.ndarray, duration: float, dt: float) -> np.ndarray:
    """State after ``duration`` s from ``x`` with the control ``u`` held (zero-order hold of (39)),
    RK4 with steps of at most ``dt`` (the last one shortened): the open-loop prediction of the state
    at the next slot boundary from the latest measurement."""
    x = np.asarray(x, dtype=float).reshape(-1).copy()
    u = np.asarray(u, dtype=float).reshape(-1)
    if duration <= 0:
        return x
    n = int(np.ceil(duration / dt - 1e-9))
    h = duration / n
    for _ in range(n):
        x = rk4_step(model, x, u, h)
    if not np.all(np.isfinite(x)):
        raise ValueError('prediction diverged (non-finite state)')
    return x


def predict_tracking(model: Any, plan: PlanInForce, x_meas: np.ndarray, t_meas: float, t_target: float,
                     Ts: float, K: int) -> np.ndarray:
    """State at ``t_target`` assuming the tracker keeps the present tracking error: the plan in
    force's state there plus (x_meas - the plan's state at t_meas) (linear interpolation on the
    RK4 grid).  Between two boundaries the plant's tracker flies the plan in force, so the
    open-loop model rollout of :func:`predict_state` (no feedback, no disturbance) drifts from
    where the vehicle will be: under the gale profile by ~5 m in one 1 s slot, a jump of the new
    reference the tracker did not survive.  The plan is rolled out with its own external
    acceleration (:meth:`PlanInForce.model_of`)."""
    ro = rollout(plan.model_of(model), plan.x0, plan.controls, Ts, K)
    t = plan.first_slot * Ts + ro.t

    def at(tt: float) -> np.ndarray:
        return np.array([np.interp(tt, t, ro.x[:, i]) for i in range(ro.x.shape[1])])
    x_meas = np.asarray(x_meas, float).reshape(-1)
    return at(t_target) + (x_meas - at(t_meas))


def estimate_external_accel(t: np.ndarray, states: np.ndarray, params: Any) -> Optional[np.ndarray]:
    """The constant external horizontal acceleration a_ext (x, y) [m/s^2] that explains measured
    6-DoF states (33) ``states`` (N, 10) at times ``t`` (N,): the velocity change over the span
    minus what the vehicle's own translational rows of (36) give along it (lift at the measured
    attitude, drag at the measured velocity; trapezoid rule on the samples), per second,

        a_ext = (v(t_N) - v(t_1) - int h_v(x(t)) dt) / (t_N - t_1).

    The integral form differentiates nothing (the noise of one velocity sample enters divided by
    the span).  None with fewer than 2 samples or a span of zero."""
    from uav_dynamics_sim.models import SixDofModel
    t = np.asarray(t, dtype=float).reshape(-1)
    x = np.asarray(states, dtype=float)
    if len(t) < 2 or not t[-1] > t[0]:
        return None
    own = SixDofModel(params).f(x, np.zeros((len(t), 3)))[:, 2:4]   # translational rows: u-free
    integral = np.sum(0.5 * (own[1:] + own[:-1]) * np.diff(t)[:, None], axis=0)
    a = (x[-1, 2:4] - x[0, 2:4] - integral) / (t[-1] - t[0])
    return a if np.all(np.isfinite(a)) else None


def compensate_controls(model: Any, controls: np.ndarray, a_from: Optional[np.ndarray],
                        a_to: Optional[np.ndarray]) -> np.ndarray:
    """Controls of (13) that give the same acceleration under the external acceleration ``a_to``
    as ``controls`` give under ``a_from`` (so a rollout from the same state flies the same path):
    g tan(chi') (cos delta', sin delta') = g tan(chi) (cos delta, sin delta) + a_from - a_to, with
    chi' clipped to [0, chi_max] and delta' the nearest angle to delta.  A 6-DoF model (controls:
    torques (34), no such closed form) and a_from = a_to keep the controls as they are."""
    u = np.asarray(controls, dtype=float)
    a0 = np.zeros(2) if a_from is None else np.asarray(a_from, float)
    a1 = np.zeros(2) if a_to is None else np.asarray(a_to, float)
    if model.name != '3dof' or np.array_equal(a0, a1) or not len(u):
        return u.copy()
    g = model.params.g
    chi, delta = u[:, 0], u[:, 1]
    b = g * np.tan(chi)[:, None] * np.column_stack([np.cos(delta), np.sin(delta)]) + (a0 - a1)[None, :]
    chi_new = np.clip(np.arctan(np.hypot(b[:, 0], b[:, 1]) / g), model.control_lower[0], model.control_upper[0])
    d = np.arctan2(b[:, 1], b[:, 0])
    delta_new = delta + (d - delta + np.pi) % (2.0 * np.pi) - np.pi
    return np.column_stack([chi_new, delta_new])


class WindowProblem(TrajectoryProblem):
    """(P2.7) on a window, with the terminal velocity term of the rejoin condition in Omega (45)."""

    def __init__(self, *args: Any, v_target: Optional[np.ndarray] = None, velocity_scale_mps: float = 1.0,
                 attitude_target: Optional[np.ndarray] = None, attitude_scale_rad: float = 0.05,
                 rate_scale_radps: float = 0.25, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.v_target = None if v_target is None else np.asarray(v_target, float).reshape(2)
        self.v_scale2 = float(velocity_scale_mps) ** 2
        # 6-DoF: attitude and body rates (state 4..9) at the window's end, so that the tail (the
        # old plan's torques, open loop) starts from the state it was planned from
        self.att_target = None
        if attitude_target is not None and self.model.nx == 10:
            self.att_target = np.asarray(attitude_target, float).reshape(6)
            self.att_w = 1.0 / np.array([attitude_scale_rad] * 3 + [rate_scale_radps] * 3) ** 2

    def terms(self, ev: Any, varsigma: float, pen: Optional[PenaltyOptions] = None, want_grad: bool = True) -> dict:
        out = super().terms(ev, varsigma, pen, want_grad)
        if self.v_target is not None:
            dv = ev.x[-1, 2:4] - self.v_target
            out['Omega'] += float(dv @ dv) / self.v_scale2
            if want_grad:
                out['gx_Omega'][-1, 2:4] += 2.0 * dv / self.v_scale2
        if self.att_target is not None:
            da = ev.x[-1, 4:10] - self.att_target
            out['Omega'] += float(self.att_w @ (da * da))
            if want_grad:
                out['gx_Omega'][-1, 4:10] += 2.0 * self.att_w * da
        return out


@dataclass
class WindowResult:
    """Outcome of :func:`replan_window` (scipy.optimize style).

    ``status``: 0 the window plan passes the acceptance test, 3 it does not (``message`` says why),
    4 error.  ``plan``: the new plan in force (slots first_slot .. P-1) when ``success``."""

    status: int
    success: bool
    message: str
    nit: int
    latency_s: float
    first_slot: int
    window_slots: int
    terminal: str                     # 'goal' (38e) or 'rejoin' (the nominal plan's state)
    controls: np.ndarray              # (window_slots, nu)
    avg_rate: float                   # R_ave over the window
    terminal_error_m: float           # |p(end) - terminal target| (acceptance re-integration)
    terminal_velocity_error_mps: float
    plan: Optional[PlanInForce] = None
    problem: Optional[WindowProblem] = field(default=None, repr=False)
    warm: bool = True
    start_controls: Optional[np.ndarray] = field(default=None, repr=False)   # the optimiser's start


def window_options(opts: PlannerOptions, sqp_maxiter: int = 10) -> PlannerOptions:
    """The options of a real-time replan: the mission's options with one Algorithm 3 solve of at
    most ``sqp_maxiter`` SLSQP iterations (no mu loop, no step-9 adjustment: the warm start is
    already near the solution), and a short polishing step only if that ends infeasible."""
    return opts.replace(sqp_maxiter=int(sqp_maxiter), polish_maxiter=min(opts.polish_maxiter, 3 * int(sqp_maxiter)),
                        polish_rounds=1,
                        penalty=dataclasses.replace(opts.penalty, max_penalty_rounds=1, max_adjustments=0))


def window_problem(scn: Scenario, model: Any, nominal_states: np.ndarray, x_pred: np.ndarray, first_slot: int,
                   horizon_slots: int, beams: Sequence[Any], opts: PlannerOptions,
                   rejoin_velocity: bool = True, velocity_scale_mps: float = 1.0) -> tuple[WindowProblem, str]:
    """The window problem of slots first_slot .. first_slot + H_w - 1 (module docstring).

    ``nominal_states`` (P + 1, nx): revision 0's states at the slot boundaries; ``beams``: the
    H_w per-slot beams of the window.  Returns (problem, terminal kind)."""
    P, K = scn.num_slots, steps_per_slot(scn)
    if not 0 < first_slot < P:
        raise ValueError(f'replan: first_slot must be in 1 .. {P - 1}, got {first_slot}')
    hw = min(int(horizon_slots), P - first_slot)
    if hw < 1:
        raise ValueError(f'replan: horizon_slots must be >= 1, got {horizon_slots}')
    end = first_slot + hw
    if end == P:
        target, kind = np.asarray(scn.goal, float), 'goal'
        v_target = np.asarray(nominal_states[end, 2:4], float) if rejoin_velocity else None
    else:
        target = np.asarray(nominal_states[end, :2], float)
        v_target = np.asarray(nominal_states[end, 2:4], float) if rejoin_velocity else None
        kind = 'rejoin'
    x_pred = np.asarray(x_pred, float)
    wscn = dataclasses.replace(scn, horizon_s=hw * scn.slot_duration_s, num_slots=hw, goal=target,
                               start=x_pred[:2].copy())
    # the attitude part only where the window rejoins (at the goal the vehicle may end as it likes);
    # WindowProblem keeps it for the 6-DoF model only
    att_target = np.asarray(nominal_states[end, 4:], float) if kind == 'rejoin' and rejoin_velocity else None
    prob = WindowProblem(wscn, model, x_pred, list(beams)[:hw], K, opts.penalty, rotor_margin=opts.rotor_margin,
                         gain_margin=opts.gain_margin, v_target=v_target, velocity_scale_mps=velocity_scale_mps,
                         attitude_target=att_target)
    return prob, kind


def replan_window(scn: Scenario, model: Any, plan: PlanInForce, nominal_states: np.ndarray, x_pred: np.ndarray,
                  first_slot: int, horizon_slots: int = 10, opts: Optional[PlannerOptions] = None,
                  warm: bool = True, rejoin_velocity: bool = True, velocity_scale_mps: float = 1.0,
                  external_accel: Optional[np.ndarray] = None) -> WindowResult:
    """One receding-horizon replan for the slot boundary ``first_slot`` from the predicted state
    ``x_pred`` (module docstring): warm-started from ``plan`` shifted (``warm``) or cold from the
    initial trajectory; the new plan in force is the window's controls plus ``plan``'s tail.
    ``external_accel`` (x, y) [m/s^2]: the window's model carries it (the estimated wind), and
    ``plan``'s controls are carried over to it first (:func:`compensate_controls`).

    Runs with one OpenBLAS thread (:class:`isac_common.accel.blas_threads`), as a full plan does:
    SLSQP's dense QP on H nu + 1 variables is tiny, and OpenBLAS's busy-waiting worker threads made
    it the largest cost of a replan on the 2 shared cores (bench/bench_replan.py, paper P1 warm:
    0.44 -> 0.21 s per replan in one process)."""
    with blas_threads(1):
        return _replan_window(scn, model, plan, nominal_states, x_pred, first_slot, horizon_slots, opts, warm,
                              rejoin_velocity, velocity_scale_mps, external_accel)


def _replan_window(scn: Scenario, model: Any, plan: PlanInForce, nominal_states: np.ndarray, x_pred: np.ndarray,
                   first_slot: int, horizon_slots: int, opts: Optional[PlannerOptions], warm: bool,
                   rejoin_velocity: bool, velocity_scale_mps: float,
                   external_accel: Optional[np.ndarray]) -> WindowResult:
    t0 = time.perf_counter()
    opts = opts or PlannerOptions()
    if first_slot < plan.first_slot or first_slot >= plan.first_slot + len(plan.controls):
        raise ValueError(f'replan: slot {first_slot} is outside the plan in force (slots {plan.first_slot} .. '
                         f'{plan.first_slot + len(plan.controls) - 1})')
    off = first_slot - plan.first_slot
    a_ext = None if external_accel is None else np.asarray(external_accel, float).reshape(2).copy()
    wmodel = model if a_ext is None else model.with_external_accel(a_ext)
    carried = compensate_controls(model, plan.controls[off:], plan.external_accel, a_ext)
    prob, kind = window_problem(scn, wmodel, nominal_states, x_pred, first_slot, horizon_slots,
                                plan.beams[off:], opts, rejoin_velocity, velocity_scale_mps)
    hw, K = prob.P, prob.K
    if warm:
        u0 = carried[:hw].copy()
    else:
        u0, _ = initial_controls(prob.scn, wmodel, prob.x0, K, opts)
    try:
        sol = solve_trajectory(prob, u0, opts, None, prob.beams)
    except (ValueError, FloatingPointError, np.linalg.LinAlgError) as exc:
        return WindowResult(4, False, f'{type(exc).__name__}: {exc}', 0, time.perf_counter() - t0, first_slot, hw,
                            kind, u0, float('nan'), float('nan'), float('nan'), None, prob, warm, u0)
    chk = sol.check
    xe = chk.fine_states[-1] if chk.fine_states is not None else prob.evaluate(sol.controls, False).x[-1]
    verr = float(np.linalg.norm(xe[2:4] - prob.v_target)) if prob.v_target is not None else 0.0
    new_plan = None
    feasible = bool(sol.feasible)
    msg = f'window slots {first_slot}-{first_slot + hw - 1} ({kind}): ' + sol.message
    if feasible:
        tail = carried[hw:]
        controls = np.vstack([sol.controls, tail]) if len(tail) else sol.controls.copy()
        if len(tail):
            bad = remainder_violation(scn, wmodel, nominal_states, x_pred, first_slot, plan.beams[off:],
                                      controls, opts)
            if bad:
                feasible = False
                msg += f'; revision refused: {bad}'
        if feasible:
            new_plan = PlanInForce(scheme=plan.scheme, revision=plan.revision + 1, first_slot=first_slot,
                                   x0=np.asarray(x_pred, float).copy(), controls=controls,
                                   beams=list(plan.beams[off:]), external_accel=a_ext)
    return WindowResult(status=0 if feasible else 3, success=feasible, message=msg,
                        nit=int(sol.sqp_iterations), latency_s=time.perf_counter() - t0, first_slot=first_slot,
                        window_slots=hw, terminal=kind, controls=sol.controls.copy(), avg_rate=float(sol.avg_rate),
                        terminal_error_m=float(chk.terminal_error), terminal_velocity_error_mps=verr,
                        plan=new_plan, problem=prob, warm=warm, start_controls=np.asarray(u0, float).copy())


def remainder_violation(scn: Scenario, model: Any, nominal_states: np.ndarray, x_pred: np.ndarray,
                        first_slot: int, beams: Sequence[Any], controls: np.ndarray,
                        opts: PlannerOptions) -> str:
    """Why a revision (window controls + the plan in force's tail, slots first_slot .. P-1, from
    ``x_pred``) cannot be flown, or '' if it can: on the planner's RK4 grid its speed must stay
    within V_max (38b), the 6-DoF rotor speeds within the envelope, and it must end within
    ``terminal_tol_m`` of p_F (38e), as a plan must.  The window alone passed the acceptance test;
    the tail is the old controls from the window's end state, and for the 6-DoF model an attitude
    or rate mismatch there makes that open-loop torque sequence drift (a gale study saw revisions
    end 22-336 m from p_F, some at 400-1100 m/s; with a 5 m bound the adopted P2 revisions still
    ended flights 3.5 m off on average, against 0.48 m open loop).  The gains along the tail are
    not a refusal reason: the beams are the plan in force's and the next replans see them."""
    prob, _ = window_problem(scn, model, nominal_states, x_pred, first_slot, scn.num_slots - first_slot,
                             beams, opts, rejoin_velocity=False)
    summ = prob.violation_summary(prob.evaluate_values(controls))
    why = []
    if not summ['max_speed'] <= scn.v_max * (1 + opts.speed_rel_tol):
        why.append(f"speed {summ['max_speed']:.3g} > V_max {scn.v_max:g} m/s")
    if not summ['rotor_excess'] <= 0.0:
        why.append(f"rotor speeds squared {summ['rotor_excess']:.3g} hover units outside the envelope")
    if not summ['terminal_error'] <= opts.terminal_tol_m:
        why.append(f"ends {summ['terminal_error']:.3g} m from p_F (> {opts.terminal_tol_m:g} m)")
    return ', '.join(why)


def revision_result(plan: PlanInForce, model: Any, scn: Scenario) -> Any:
    """A PlanResult-like record of a revision (slots first_slot .. P-1, absolute times) for the
    message conversions of :mod:`isac_planner.conversions`: its controls rolled out (40) from its
    predicted start state on the planner's RK4 grid (with its external acceleration a_ext).

    The trajectory's acceleration is the vehicle's own, p'' - a_ext (lift and drag of the model at
    the planned state): the plant's tracker inverts the reference acceleration by (36) without any
    wind to get the attitude it flies (P1 waypoints), so that attitude is the plan's and the
    wind it was planned for adds a_ext.  Without a_ext it is p'' itself."""
    from types import SimpleNamespace

    from .planner import fine_trajectory
    K, Ts = steps_per_slot(scn), scn.slot_duration_s
    pmodel = plan.model_of(model)
    ro = rollout(pmodel, plan.x0, plan.controls, Ts, K)
    u_pt = np.vstack([plan.controls[ro.slot_of_step], plan.controls[-1:]])
    t0 = plan.first_slot * Ts
    traj = fine_trajectory(pmodel, ro.x, ro.t + t0, u_pt)
    if plan.external_accel is not None:
        traj.acceleration[:] -= np.asarray(plan.external_accel, float)[None, :]
    return SimpleNamespace(model=model.name, scheme=plan.scheme, controls=plan.controls,
                           slot_times=ro.slot_times + t0, initial_state=plan.x0, trajectory=traj,
                           beams=plan.beams, waypoints=ro.x_slot_boundaries[:, :2], revision=plan.revision,
                           first_slot=plan.first_slot)


def window_scaler(prob: WindowProblem, opts: PlannerOptions) -> ControlScaler:
    """The box (41) of a window problem (for :func:`isac_planner.exact_penalty.check_plan`)."""
    return ControlScaler(prob.model, opts, prob.P)


def window_check(prob: WindowProblem, u: np.ndarray, opts: PlannerOptions) -> Any:
    """The acceptance test of window controls ``u``."""
    return check_plan(prob, u, opts, window_scaler(prob, opts), prob.beams)
