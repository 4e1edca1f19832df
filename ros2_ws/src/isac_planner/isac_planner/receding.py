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
acceleration a_ext (``external_accel``; the wind force / mass estimated from the odometry by the
disturbance observer, :mod:`uav_dynamics_sim.disturbance_observer`), on the translational rows of (13) / (36)
(``uav_dynamics_sim._equations.P_AX_EXT``): the window plan then knows the wind it flies in.  The
plan in force's controls are first carried over to it (:func:`compensate_controls`, 3-DoF: the
same acceleration of (13) under the new a_ext), so the warm start and the tail fly the same path
under the estimated wind.  None (default): the nominal model, bit-identical to a plan without it.

Warm start: the plan in force's controls of the window's slots (the plan shifted by f - first_slot);
cold start: the initial trajectory of :mod:`isac_planner.initial` for the window.  The new plan in
force is the window's controls followed by a tail (slots f + H_w .. P-1), from the predicted state;
its beams are the plan in force's (the beamformer serves them).  The tail is the plan in force's
controls (3-DoF), or with a :class:`TailTracker` (6-DoF) the nominal torques corrected slot by slot
by a time-varying LQR on the nominal plan's linearised slot map, so that the tail flies back onto
the nominal path instead of amplifying the window's small end-state mismatch through the open-loop
torque chain.  It becomes the plan in force only if that whole remainder can be flown
(:func:`remainder_violation`: V_max, the rotor envelope, ending near p_F); otherwise the replan is
refused (status 3) and the old plan stays in force.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from isac_common.accel import blas_threads
from isac_common.scenario import Scenario
from uav_dynamics_sim import vehicle_models
from uav_dynamics_sim.integrate import rk4_step, rollout, rollout_with_sensitivities

from .moving_users import planning_users
from ._sens import adjoint_gradient
from .algorithm1 import steps_per_slot
from .exact_penalty import solve_trajectory
from .initial import initial_controls
from .options import PenaltyOptions, PlannerOptions
from .trajectory import TrajectoryProblem

__all__ = ['PlanInForce', 'WindowProblem', 'WindowResult', 'TailTracker', 'initial_plan_in_force', 'predict_state',
           'predict_tracking', 'predict_boundary', 'compensate_controls', 'tail_tracker', 'window_problem',
           'window_options', 'replan_window', 'revision_result']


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
    if not vehicle_models.known(res.model):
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
    acceleration (:meth:`PlanInForce.model_of`).

    6-DoF (33) without an external acceleration in the plan: only the translational error
    (position, velocity) is carried; attitude and body rates are the plan's.  The measured attitude
    is the tracker's answer to forces the model does not have (under the gale profile the vehicle
    leans ~27 deg into a 15 N wind and its rates carry the gusts: measured -15 .. -38 deg pitch and
    up to 130 deg/s from the plan's on seed 0), so in the wind-free model of the window that
    state accelerates away at ~5 m/s^2 and its torque chain tumbles (tilts of 130-260 deg inside
    the window, through the Euler-angle singularity at 90 deg where the 10x finer re-integration
    of the acceptance test leaves the RK4 grid by 10-170 m).  The plan's attitude is the one the
    model flies the plan's path with, and the plant's reference of the revision (its rollout from
    this state) then continues the old reference's attitude at the switch."""
    pmodel = plan.model_of(model)
    ro = rollout(pmodel, plan.x0, plan.controls, Ts, K)
    t = plan.first_slot * Ts + ro.t

    def at(tt: float) -> np.ndarray:
        return np.array([np.interp(tt, t, ro.x[:, i]) for i in range(ro.x.shape[1])])
    x_meas = np.asarray(x_meas, float).reshape(-1)
    err = x_meas - at(t_meas)
    if vehicle_models.spec_of(model).plant_state and plan.external_accel is None:
        err[4:] = 0.0
    return at(t_target) + err


def predict_boundary(model: Any, plan: PlanInForce, x_meas: np.ndarray, t_meas: float, t_target: float,
                     Ts: float, K: int, prediction: str = 'tracking', dt: float = 0.01,
                     external_accel: Optional[np.ndarray] = None) -> np.ndarray:
    """The state predicted at the next slot boundary ``t_target`` from the measurement ``x_meas``
    at ``t_meas``: ``prediction`` 'tracking' (:func:`predict_tracking`: no dynamics integrated, the
    present tracking error held) or 'model' (:func:`predict_state`: the model rolled out with the
    plan in force's control of the slot held, no feedback).  The model rollout carries the
    estimated external acceleration ``external_accel`` (the disturbance observer's force / mass,
    x, y [m/s^2]) when given, else the one the plan in force was planned with: the plan's controls
    are the vehicle's own (a revision's feed-forward is p'' - a_ext, :func:`revision_result`), the
    wind adds what is estimated now."""
    if prediction == 'model':
        m = model.with_external_accel(external_accel) if external_accel is not None else plan.model_of(model)
        slot = int(np.floor(t_target / Ts + 1e-9)) - 1
        return predict_state(m, x_meas, plan.slot_controls(slot), t_target - t_meas, dt)
    if prediction != 'tracking':
        raise ValueError(f"prediction must be 'tracking' or 'model', not {prediction!r}")
    return predict_tracking(model, plan, x_meas, t_meas, t_target, Ts, K)


def compensate_controls(model: Any, controls: np.ndarray, a_from: Optional[np.ndarray],
                        a_to: Optional[np.ndarray], chi_hi: Optional[float] = None) -> np.ndarray:
    """Controls of (13) that give the same acceleration under the external acceleration ``a_to``
    as ``controls`` give under ``a_from`` (so a rollout from the same state flies the same path):
    g tan(chi') (cos delta', sin delta') = g tan(chi) (cos delta, sin delta) + a_from - a_to, with
    chi' clipped to [0, chi_hi] (default chi_max; a revision passes its planning envelope's) and
    delta' the nearest angle to delta: the model spec's ``shift`` (3-DoF).  A model without one
    (6-DoF: torques (34), no such closed form) and a_from = a_to keep the controls as they are."""
    u = np.asarray(controls, dtype=float)
    a0 = np.zeros(2) if a_from is None else np.asarray(a_from, float)
    a1 = np.zeros(2) if a_to is None else np.asarray(a_to, float)
    shift = vehicle_models.spec_of(model).shift
    if shift is None or np.array_equal(a0, a1) or not len(u):
        return u.copy()
    return shift(model, u, a0 - a1, chi_hi)


# Weight of the window's attitude-deviation term in Q (6-DoF with a TailTracker; WindowProblem), in
# bit/s/Hz per unit of the time-averaged scaled squared deviation.  Measured (gale study, P2, gain
# margin 0.12, seed 0, at 2f2e40f's plant controller): weight 1 left the goal windows of slots
# 49-57 44-160 deg/s off the nominal rates, the rotors saturated for 3.6 s and the flight ended
# 18.3 m from p_F; weight 10: 0.52 m, 0.45 s saturated (10 seeds: the commit message).
ATTITUDE_WEIGHT = 10.0


@dataclass
class TailTracker:
    """Tail controls that fly a revision back onto the nominal plan (revision 0) after its window.

    A 6-DoF revision's tail used to be the plan in force's torques (34), open loop from the
    window's end state: the torque -> rate -> attitude -> velocity -> position chain integrates any
    end-state mismatch four times, and windows that met their own rejoin terms (end errors
    0.01-0.34 m, 0.01-0.4 m/s, 0-1.3 deg, 0.1-6.5 deg/s) gave remainders ending 0.5-340 m from
    p_F (paper scenario, gale profile, seed 0, 9f0d4e0's plant: every one of 44 solved rejoin
    windows refused).
    Here slot n's control is u_nom,n - K_n (x_n - x_nom,n), clipped to the box (41), with x_n the
    model's state at tau_n (RK4 on the planner's grid) and K_n the gains of the time-varying
    discrete LQR on the nominal slot map x_{n+1} = F_n x_n + G_n u_n (the product of the exact RK4
    step Jacobians along revision 0).  The same windows' remainders then end 0-0.22 m from p_F
    with torque changes of at most 1.3 % of U_max.  The controls stay piecewise constant per slot
    (39): the revision is a control profile like any other and passes the same checks."""

    x_nom: np.ndarray          # (P + 1, nx) revision 0's states at the slot boundaries
    u_nom: np.ndarray          # (P, nu) revision 0's controls
    gains: np.ndarray          # (P, nu, nx) K_n
    lower: np.ndarray          # the box (41)
    upper: np.ndarray

    def path(self, model: Any, first_slot: int, num_slots: int, Ts: float, K: int) -> np.ndarray:
        """Revision 0's states on the planner's RK4 grid over slots first_slot .. + num_slots - 1
        ((num_slots K + 1, nx): its controls rolled out from its boundary state, as the plan is)."""
        return rollout(model, self.x_nom[first_slot], self.u_nom[first_slot:first_slot + num_slots], Ts, K).x

    def controls(self, model: Any, x_start: np.ndarray, first_slot: int, Ts: float, K: int) -> np.ndarray:
        """Controls (P - first_slot, nu) of slots first_slot .. P-1 from the state ``x_start`` at
        tau_first (closed loop on the model, piecewise constant per slot)."""
        P, nu = len(self.u_nom), self.u_nom.shape[1]
        x = np.asarray(x_start, float).reshape(-1).copy()
        out = np.empty((max(P - first_slot, 0), nu))
        for i, n in enumerate(range(first_slot, P)):
            u = np.clip(self.u_nom[n] - self.gains[n] @ (x - self.x_nom[n]), self.lower, self.upper)
            out[i] = u
            if i + 1 < len(out):
                x = rollout(model, x, u[None, :], Ts, K).x[-1]
        return out


def tail_tracker(model: Any, plan: PlanInForce, Ts: float, K: int,
                 state_scales: Sequence[float] = (1.0, 1.0, 0.05, 0.25), torque_scale: float = 1e3, terminal_weight: float = 100.0) -> TailTracker:
    """The :class:`TailTracker` of revision 0 ``plan``: LQR weights Q = diag(1 / s^2) with the
    scales s of position [m], velocity [m/s], attitude [rad] and body rates [rad/s] (those of the
    window's rejoin terms), R = I / ``torque_scale``^2 [rad^2/s^2] (useful torques are ~1 % of
    U_max), terminal weight ``terminal_weight`` Q; the backward Riccati recursion over the slots."""
    if not vehicle_models.spec_of(model).plant_state:
        raise ValueError('tail_tracker: a model of the plant state (33) only (6-DoF)')
    ro = rollout_with_sensitivities(plan.model_of(model), plan.x0, plan.controls, Ts, K)
    P, nx, nu = len(plan.controls), model.nx, model.nu
    F, G = np.empty((P, nx, nx)), np.empty((P, nx, nu))
    for n in range(P):
        Fn, Gn = np.eye(nx), np.zeros((nx, nu))
        for k in range(n * K, (n + 1) * K):
            Fn, Gn = ro.A_k[k] @ Fn, ro.A_k[k] @ Gn + ro.B_k[k]
        F[n], G[n] = Fn, Gn
    sp, sv, sa, sr = (float(v) for v in state_scales)
    Q = np.diag(1.0 / np.array([sp, sp, sv, sv, sa, sa, sa, sr, sr, sr]) ** 2)
    R = np.eye(nu) / float(torque_scale) ** 2
    S = terminal_weight * Q
    gains = np.empty((P, nu, nx))
    for n in range(P - 1, -1, -1):
        A, B = F[n], G[n]
        gains[n] = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
        S = Q + A.T @ S @ (A - B @ gains[n])
        S = 0.5 * (S + S.T)
    return TailTracker(x_nom=ro.x[::K].copy(), u_nom=np.asarray(plan.controls, float).copy(), gains=gains,
                       lower=np.asarray(model.control_lower, float), upper=np.asarray(model.control_upper, float))


class WindowProblem(TrajectoryProblem):
    """(P2.7) on a window, with the terminal velocity term of the rejoin condition in Omega (45).

    6-DoF with ``attitude_path`` (the nominal plan's states on the window's RK4 grid): the
    objective Q also carries ``attitude_weight`` times the time average of the scaled squared
    attitude and body-rate deviation from it, att_w . (x[4:10] - x_nom[4:10])^2 (the scales of the
    rejoin terms).  Why: without it the windows buy rate with manoeuvres the plant's tracker cannot
    follow in the gale (paper scenario, seed 0, 9f0d4e0's plant: from slot 20 on windows changed the torques by up to
    15 % of U_max for +1-7 bit/s/Hz over the window, 20-40 deg and 55-110 deg/s off the nominal
    attitude; the vehicle left its reference at slot 35 and ended 224 m from p_F)."""

    def __init__(self, *args: Any, v_target: Optional[np.ndarray] = None, velocity_scale_mps: float = 1.0,
                 attitude_target: Optional[np.ndarray] = None, attitude_scale_rad: float = 0.05,
                 rate_scale_radps: float = 0.25, attitude_path: Optional[np.ndarray] = None,
                 attitude_weight: float = 0.0, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.v_target = None if v_target is None else np.asarray(v_target, float).reshape(2)
        self.v_scale2 = float(velocity_scale_mps) ** 2
        self.att_w = 1.0 / np.array([attitude_scale_rad] * 3 + [rate_scale_radps] * 3) ** 2
        # 6-DoF: attitude and body rates (state 4..9) at the window's end, so that the tail starts
        # from the state it was planned from
        self.att_target = None
        if attitude_target is not None and self.rotor:
            self.att_target = np.asarray(attitude_target, float).reshape(6)
        self.att_path = None
        if attitude_path is not None and self.rotor and attitude_weight > 0:
            self.att_path = np.asarray(attitude_path, float)[:, 4:10]
            if self.att_path.shape != (self.P * self.K + 1, 6):
                raise ValueError(f'attitude_path: expected {self.P * self.K + 1} grid states, got {len(self.att_path)}')
            self.att_cw = float(attitude_weight) * self.wg[:, None] * self.att_w[None, :] / self.T

    def _attitude_cost(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """The running attitude term of Q and its state gradient (grid, 6)."""
        d = x[:, 4:10] - self.att_path
        return float(np.sum(self.att_cw * d * d)), 2.0 * self.att_cw * d

    def objective(self, controls: np.ndarray) -> tuple[float, np.ndarray]:
        f, g = super().objective(controls)
        if self.att_path is None:
            return f, g
        ev = self.evaluate(controls)
        c, gd = self._attitude_cost(ev.x)
        gx = np.zeros_like(ev.x)
        gx[:, 4:10] = gd
        return f + c, g + adjoint_gradient(ev.ro.A_k, ev.ro.B_k, ev.ro.slot_of_step, gx, self.P)

    def terms(self, ev: Any, varsigma: float, pen: Optional[PenaltyOptions] = None, want_grad: bool = True) -> dict:
        out = super().terms(ev, varsigma, pen, want_grad)
        if self.att_path is not None:
            c, gd = self._attitude_cost(ev.x)
            out['Q'] += c
            if want_grad:
                out['gx_Q'][:, 4:10] += gd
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
                   rejoin_velocity: bool = True, velocity_scale_mps: float = 1.0,
                   attitude_path: Optional[np.ndarray] = None,
                   attitude_weight: float = 0.0, slot_users: Optional[np.ndarray] = None,
                   slot_user_weights: Optional[np.ndarray] = None) -> tuple[WindowProblem, str]:
    """The window problem of slots first_slot .. first_slot + H_w - 1 (module docstring).

    ``nominal_states`` (P + 1, nx): revision 0's states at the slot boundaries; ``beams``: the
    H_w per-slot beams of the window.  ``slot_users`` (>= H_w, M, 2) / ``slot_user_weights``
    (>= H_w, M): the users of the window's slots (the planner's prediction from their reports,
    :meth:`isac_planner.replan_session.ReplanSession.window_users`; first H_w rows used); None: the
    scenario's (its tracks on the window's clock, or its fixed users and weights).  Returns
    (problem, terminal kind)."""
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
    # the attitude part where the window rejoins; at the goal only with the nominal attitude path
    # (6-DoF replanning): there a goal window free to end as it likes ended in a manoeuvre the plant's
    # tracker lost (seed 0 of the gale study: windows 49-54 44-80 deg/s off the nominal rates, the
    # vehicle 28 m from p_F); WindowProblem keeps it for the 6-DoF model only
    att_target = (np.asarray(nominal_states[end, 4:], float)
                  if rejoin_velocity and (kind == 'rejoin' or attitude_path is not None) else None)
    prob = WindowProblem(wscn, model, x_pred, list(beams)[:hw], K, opts.penalty, rotor_margin=opts.rotor_margin,
                         gain_margin=opts.gain_margin, envelope=opts.envelope(model.params), v_target=v_target, velocity_scale_mps=velocity_scale_mps,
                         attitude_target=att_target, attitude_path=attitude_path, attitude_weight=attitude_weight,
                         slot_users=(planning_users(scn, first_slot, hw) if slot_users is None   # the tracks' clock
                                     else np.asarray(slot_users, float)[:hw]),
                         slot_user_weights=None if slot_user_weights is None else np.asarray(slot_user_weights, float)[:hw])
    return prob, kind


def replan_window(scn: Scenario, model: Any, plan: PlanInForce, nominal_states: np.ndarray, x_pred: np.ndarray,
                  first_slot: int, horizon_slots: int = 10, opts: Optional[PlannerOptions] = None,
                  warm: bool = True, rejoin_velocity: bool = True, velocity_scale_mps: float = 1.0,
                  external_accel: Optional[np.ndarray] = None, tail: Optional[TailTracker] = None,
                  attitude_weight: float = ATTITUDE_WEIGHT, slot_users: Optional[np.ndarray] = None,
                  slot_user_weights: Optional[np.ndarray] = None) -> WindowResult:
    """One receding-horizon replan for the slot boundary ``first_slot`` from the predicted state
    ``x_pred`` (module docstring): warm-started from ``plan`` shifted (``warm``) or cold from the
    initial trajectory; the new plan in force is the window's controls plus ``plan``'s tail.
    ``external_accel`` (x, y) [m/s^2]: the window's model carries it (the estimated wind), and
    ``plan``'s controls are carried over to it first (:func:`compensate_controls`).  ``tail``: the
    revision's tail after the window is ``tail``'s controls from the window's end state (module
    docstring) instead of ``plan``'s, and the window's objective carries ``attitude_weight`` times
    the attitude deviation from the nominal path (:class:`WindowProblem`).  ``slot_users`` /
    ``slot_user_weights``: the users of the window's slots (:func:`window_problem`; None: the
    scenario's, bit-identical to a replan without them).

    Runs with one OpenBLAS thread (:class:`isac_common.accel.blas_threads`), as a full plan does:
    SLSQP's dense QP on H nu + 1 variables is tiny, and OpenBLAS's busy-waiting worker threads made
    it the largest cost of a replan on the 2 shared cores (bench/bench_replan.py, paper P1 warm:
    0.44 -> 0.21 s per replan in one process)."""
    with blas_threads(1):
        return _replan_window(scn, model, plan, nominal_states, x_pred, first_slot, horizon_slots, opts, warm,
                              rejoin_velocity, velocity_scale_mps, external_accel, tail, attitude_weight,
                              slot_users, slot_user_weights)


def _replan_window(scn: Scenario, model: Any, plan: PlanInForce, nominal_states: np.ndarray, x_pred: np.ndarray,
                   first_slot: int, horizon_slots: int, opts: Optional[PlannerOptions], warm: bool,
                   rejoin_velocity: bool, velocity_scale_mps: float,
                   external_accel: Optional[np.ndarray], tail_tracker: Optional[TailTracker],
                   attitude_weight: float, slot_users: Optional[np.ndarray] = None,
                   slot_user_weights: Optional[np.ndarray] = None) -> WindowResult:
    t0 = time.perf_counter()
    opts = opts or PlannerOptions()
    if first_slot < plan.first_slot or first_slot >= plan.first_slot + len(plan.controls):
        raise ValueError(f'replan: slot {first_slot} is outside the plan in force (slots {plan.first_slot} .. '
                         f'{plan.first_slot + len(plan.controls) - 1})')
    off = first_slot - plan.first_slot
    a_ext = None if external_accel is None else np.asarray(external_accel, float).reshape(2).copy()
    wmodel = model if a_ext is None else model.with_external_accel(a_ext)
    carried = compensate_controls(model, plan.controls[off:], plan.external_accel, a_ext,
                                  opts.envelope(model.params).chi_hi)
    path = None
    if tail_tracker is not None and attitude_weight > 0:
        path = tail_tracker.path(model, first_slot, min(int(horizon_slots), scn.num_slots - first_slot),
                                 scn.slot_duration_s, steps_per_slot(scn))
    prob, kind = window_problem(scn, wmodel, nominal_states, x_pred, first_slot, horizon_slots,
                                plan.beams[off:], opts, rejoin_velocity, velocity_scale_mps, path, attitude_weight,
                                slot_users, slot_user_weights)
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
        if len(tail) and tail_tracker is not None:    # from the window's end on the planner's grid
            x_end = prob.evaluate(sol.controls, sensitivities=False).x[-1]
            tail = tail_tracker.controls(wmodel, x_end, first_slot + hw, prob.Ts, K)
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
    """Why a revision (window controls + its tail, slots first_slot .. P-1, from
    ``x_pred``) cannot be flown, or '' if it can: on the planner's RK4 grid its speed must stay
    within V_max (38b), the 6-DoF rotor speeds within the envelope, and it must end within
    ``terminal_tol_m`` of p_F (38e), as a plan must.  The window alone passed the acceptance test;
    the tail is open loop from the window's end state (the old controls, or the
    :class:`TailTracker`'s), and for the 6-DoF model an attitude or rate mismatch there makes the
    old torque sequence drift (a gale study saw revisions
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
