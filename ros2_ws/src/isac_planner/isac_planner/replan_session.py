"""The planner node's receding-horizon replanning without rclpy (the window problem itself is
:mod:`.receding`): which slot boundaries to replan for, the state predicted there, the deadline
check and the bookkeeping of outcomes (docs/ARCHITECTURE.md, "Receding-horizon replanning").

Once the plan is published, every ``every_slots``-th slot boundary tau_s entered by the vehicle
(its plan time: the latest odometry stamp) starts a replan for the next boundary tau_{s+1}: the
state predicted there (``prediction``: 'tracking', the plan in force there plus the present
tracking error, or 'model', the model rolled out from the measurement), the window of
``horizon_slots`` slots solved warm from the plan in force, published as the next revision
(first_slot s + 1) -- only if the vehicle is still ``deadline_margin_s`` of plan time before
tau_{s+1}.  A late replan is dropped (the plan in force stays) and counted, as is a failed one.
No replan once fewer than ``min_window_slots`` slots would remain after the boundary.

Disturbance: the session owns the mission's disturbance observer
(:class:`uav_dynamics_sim.disturbance_observer.DisturbanceObserver`, fed every odometry sample and
the latest applied control; the planner node publishes its estimate on
``/uav/disturbance_estimate``).  It lives here, in the planner, because its input is the *measured*
state and the applied control -- what the plant publishes -- not the plant's internal truth, and
its one consumer is the replanner.  ``disturbance``: 'estimate' gives the window problem the
estimated force / mass as a constant external acceleration, so the window plan and its
feed-forward counter the wind; 'none' plans with the nominal model; 'auto' (default) is what the
scheme's spec says (:class:`isac_planner.schemes.ReplanSupport`: 'estimate' for P1, 'none' for P2: a 6-DoF control profile carries no external force, so the plant's
reference -- its rollout of the profile -- would not be the planned path).  The prediction of the
next boundary state (``prediction`` 'model') integrates the dynamics with the estimated force
unless ``disturbance`` is 'none' (P2 'auto' included: the prediction is the planner's own).

Rescue (:mod:`.rescue`): every odometry sample is compared with the plan in force at its plan time
and the latest control's saturation; when :class:`.rescue.RescueTrigger` fires, the loop re-plans
the *remainder* (slots f .. P-1, terminal condition p_F of (38e)) for the next boundary tau_f not
yet entered, from the state predicted there from that measurement (with the disturbance
estimate), before any routine window.  A rescue late for tau_f is tried once more for the next
boundary, as long as that is at most two slots after the trigger's slot.  When p_F is farther
than V_max times the time left (:func:`.rescue.unreachable_reason`) the outcome is 'infeasible'
with the reason; a remainder solve without an acceptable plan (its iterations are capped: no
proof that none exists) is 'failed'; either way the plan in force stays.

Users (beyond the paper, issue 26): with a :class:`isac_common.user_prediction.UserPredictor`
(``users``) the session holds the reports of ``isac/users`` (:meth:`ReplanSession.hold_reports`,
from the node's subscription) and applies them by sim time: those received by the odometry sample a
replan is measured at, never later ones (:class:`isac_common.user_prediction.HeldReports`), so a
replan's users do not depend on when the messages reached the node.  Windows and remainders then
plan for the users predicted at each of their slots' midpoints (:meth:`ReplanSession.window_users`:
rates (11) at the predicted positions, an absent user weighted 0); without reports, or with reports
that put every user where the scenario has it, present, the window problem is the scenario's (bit-
identical).  A change of the user set (a user reported gone, or back) seen at a slot boundary
entered requests a *remainder* re-plan (:meth:`ReplanSession.request_remainder_replan`, the hook for
any other change of what the remainder serves, e.g. the task set): the remainder's trajectory (slots
f .. P-1 to p_F, the rescue's problem) re-optimised for the new users with the plan in force's beams
(the beams are not re-solved: online beams are, per slot, by the beamformer), for the next boundary
not yet entered and adopted there only if in time, once more for the boundary after if late (within
two slots of the request), as a rescue; it goes before routine windows, after a pending rescue.
PlannerStatus phase 'remainder' reports its request and outcome (counters: :attr:`remainder_counts`).
"""
from __future__ import annotations

import math
import threading
import time
import traceback
from typing import Any, Callable, Optional, Sequence

import numpy as np

from isac_common.scenario import Scenario
from isac_common.simtime import SIM_TIME_OFFSET_S, slot_of
from isac_common.user_prediction import HeldReports, UserPredictor
from isac_common.vehicle import PLANT_MODEL

from . import schemes
from .moving_users import planning_users, slot_mid_times
from .options import PlannerOptions
from .rescue import PlanPath, RescueSettings, RescueTrigger, control_saturated, unreachable_reason
from .replan_rules import (ReplanReport, ReplanSettings, check_planner_config, late_reason, replan_action,
                           users_changed_reason)

__all__ = ['ReplanSettings', 'check_planner_config', 'replan_action', 'late_reason', 'users_changed_reason',
           'ReplanReport', 'ReplanSession', 'RescueSettings']


class ReplanSession:
    """Odometry bookkeeping (plan time, slot entered) from the executor's thread, and the replan
    loop in a thread of its own; ``publish(record)`` puts a revision on the plan topics,
    ``report(ReplanReport)`` tells the graph, ``debug(text)`` takes a failed replan's traceback."""

    def __init__(self, scn: Scenario, settings: ReplanSettings, options: Callable[[], PlannerOptions],
                 observer_settings: Any = None, rescue: Optional[RescueSettings] = None,
                 users: Optional[UserPredictor] = None) -> None:
        from uav_dynamics_sim.disturbance_observer import DEFAULTS, DisturbanceObserver
        self.scn, self.settings, self.options = scn, settings, options
        self.observer = DisturbanceObserver(scn.vehicle_params(), observer_settings or DEFAULTS)
        self._observer_start: Optional[float] = None     # plan time of the observer's first sample
        self.control: Optional[np.ndarray] = None        # the latest applied control (u1, u2, u3)
        self._cv = threading.Condition()
        self.odom: Any = None                 # latest odometry (message, plan time)
        self.odom_slot = -1                   # slot of the latest odometry sample (P once the horizon is over)
        self.counts = dict(adopted=0, late=0, failed=0)
        self.attempts = 0                     # replans started
        self.plan_in_force: Any = None
        self.estimate = False                 # plan windows with the estimate (begin: settings + scheme)
        self.external_accel: Optional[np.ndarray] = None   # the latest estimate (None: none yet)
        self.tail: Any = None                 # 6-DoF: receding.TailTracker of revision 0 (begin)
        self.rescue_settings = rescue or RescueSettings()
        self.trigger = RescueTrigger(self.rescue_settings)
        self.saturated = False                # the latest control sample reports saturation
        self.path: Optional[PlanPath] = None  # the plan in force's path (begin; rescue trigger)
        self.rescue_pending: Optional[tuple] = None   # (trigger slot, plan time, reason, monotonic time)
        self.rescue_counts = dict(triggered=0, adopted=0, late=0, failed=0, infeasible=0)
        self.rescue_events: list[dict] = []   # every trigger and outcome (tests, bench)
        self._rearm_t = 0.0                   # plan time the trigger re-arms at after a rescue
        # the users' reports (module docstring; None: plan for the scenario's users)
        self.reports: Optional[HeldReports] = HeldReports(users) if users is not None else None
        self.remainder_pending: Optional[tuple] = None   # (request slot, plan time, reason, monotonic time)
        self.remainder_counts = dict(requested=0, adopted=0, late=0, failed=0, infeasible=0)
        self.remainder_events: list[dict] = []   # every request and outcome (tests, bench)
        self.handled_slot = -1                # the latest boundary the loop has dealt with (tests wait on it)

    # -- the executor's side --------------------------------------------------------------------
    def observe(self, msg: Any, t: float) -> None:
        """A (validated) odometry sample at plan time ``t``; older samples than the latest are ignored."""
        if t < -1e-9:
            return
        scn = self.scn
        with self._cv:
            if self.odom is not None and t < self.odom[1]:
                return
            self.odom = (msg, t)
            x = self._observe_force(msg, t)
            s = slot_of(t, scn.slot_duration_s, scn.num_slots) if t < scn.horizon_s - 1e-9 else scn.num_slots
            if s > self.odom_slot:
                self.odom_slot = s
                self._cv.notify_all()
            if x is not None and self.path is not None and s < scn.num_slots:
                err = float(np.hypot(*(x[:2] - self.path.position(t))))
                why = self.trigger.update(t, err, self.saturated)
                if why and self.rescue_pending is None:
                    self.rescue_pending = (s, t, why, time.monotonic())
                    self._cv.notify_all()

    def observe_control(self, values: Any, rotor_speeds_squared: Sequence[float] = ()) -> None:
        """The applied control (u1, u2, u3) of a (validated) /uav/control message: held for the
        observer's next samples (it matters only when a rotor saturates; the plant publishes the
        control of a period with the odometry at its end, so this may be one period old), and
        whether a rotor is clamped (its rotors' xi_i^2: :func:`.rescue.control_saturated`) for the
        rescue trigger's next sample."""
        u = np.asarray(values, dtype=float).reshape(-1)
        if u.shape == (3,) and np.all(np.isfinite(u)):
            sat = control_saturated(rotor_speeds_squared, float(self.scn.vehicle_params().max_rotor_speed_squared))
            with self._cv:
                self.control = u
                self.saturated = sat

    def _observe_force(self, msg: Any, t: float) -> Optional[np.ndarray]:
        """Feed the disturbance observer one odometry sample (under the lock) and return its state;
        a sample that is no finite 6-DoF state is left out of it (None; the bookkeeping above
        still counts it)."""
        from uav_dynamics_sim.conversions import state_from_odometry
        try:
            x = state_from_odometry(PLANT_MODEL, msg)
        except (AttributeError, TypeError, ValueError):
            return None
        if not np.all(np.isfinite(x)):
            return None
        if self._observer_start is None:
            self._observer_start = t
        self.observer.update(t, x, self.control)
        return x

    def force_estimate(self) -> Any:
        """The observer's present estimate (``ForceEstimate``; None before the first sample)."""
        with self._cv:
            return self.observer.estimate()

    def disturbance_estimate(self, t_meas: float) -> Optional[np.ndarray]:
        """The estimated external acceleration (force / mass) [m/s^2] at the latest odometry, or
        None: with ``disturbance`` 'none', or before the observer has seen half a slot of odometry
        (its prior, zero force with a wide covariance, is no estimate)."""
        if self.settings.disturbance == 'none':
            return None
        with self._cv:
            est = self.observer.estimate()
            start = self._observer_start
        if est is None or start is None or est.t - start < 0.5 * self.scn.slot_duration_s - 1e-9:
            return None
        return est.accel_mps2

    def plan_time(self) -> float:
        with self._cv:
            return self.odom[1] if self.odom is not None else -math.inf

    def wake(self) -> None:
        with self._cv:
            self._cv.notify_all()

    # -- the replan thread ------------------------------------------------------------------------
    def begin(self, res: Any) -> None:
        """Revision 0 in force: the published plan (a P1 / P2 PlanResult)."""
        from .algorithm1 import steps_per_slot
        from .receding import initial_plan_in_force, tail_tracker
        self.plan_in_force = initial_plan_in_force(res)
        spec = schemes.get(res.scheme)
        self.model, _ = spec.vehicle(self.scn)
        self.K = steps_per_slot(self.scn)
        self.nominal = self.plan_in_force.boundary_states(self.model, self.scn.slot_duration_s, self.K)
        d = self.settings.disturbance
        self.estimate = d == 'estimate' or (d == 'auto' and spec.replan.auto_disturbance == 'estimate')
        # 6-DoF: revisions' tails fly back onto revision 0 (receding.TailTracker), not its torques open loop
        self.tail = (tail_tracker(self.model, self.plan_in_force, self.scn.slot_duration_s, self.K)
                     if spec.replan.tail_tracker else None)
        # the trigger compares with the plan in force only where the rescue is on (rescue_mode)
        path = self._rollout_path(self.plan_in_force) if self.rescue_settings.active(res.scheme) else None
        with self._cv:
            self.path = path

    def _rollout_path(self, plan: Any) -> PlanPath:
        """The plan's positions over plan time (its RK4 rollout, with its external acceleration)."""
        from uav_dynamics_sim.integrate import rollout
        Ts = self.scn.slot_duration_s
        ro = rollout(plan.model_of(self.model), plan.x0, plan.controls, Ts, self.K)
        return PlanPath(plan.first_slot * Ts + ro.t, ro.x[:, :2])

    def _adopt(self, plan: Any) -> None:
        """``plan`` (just published) is the plan in force: the trigger compares with it from its
        first boundary on."""
        ro = self._rollout_path(plan) if self.path is not None else None
        self.plan_in_force = plan
        if ro is not None:
            with self._cv:
                self.path.splice(plan.first_slot * self.scn.slot_duration_s, ro.t, ro.p)

    def loop(self, stop: threading.Event, publish: Callable[[Any], None], report: Callable[[ReplanReport], None],
             debug: Callable[[str], None]) -> None:
        done = -1
        while not stop.is_set():
            with self._cv:
                while not stop.is_set() and (self.odom is None or (
                        self.odom_slot <= done and self.rescue_pending is None and self.remainder_pending is None)):
                    self._cv.wait(0.5)
                if stop.is_set():
                    return
                s, (odom, t_meas) = self.odom_slot, self.odom
                pending = self.rescue_pending
            if pending is not None:      # priority over routine windows
                try:
                    self.rescue(pending, stop, publish, report)
                except Exception as exc:  # as for a window: a failed rescue, never a dead thread
                    debug(traceback.format_exc())
                    try:
                        report(self._rescue_record(pending[0], pending[0] + 1, 0.0, 'failed',
                                                   f'{type(exc).__name__}: {exc}'))
                    except Exception:
                        debug(traceback.format_exc())
                    self._rearm(pending[0] + 1)
                with self._cv:     # cleared and re-armed at once (observe() fires under this lock)
                    self.rescue_pending = None
                    self.trigger.disarm(self._rearm_t)
                    # routine windows resume at the next boundary entered (none for the rescue's own)
                    done = max(done, self.odom_slot)
                continue
            if s >= self.scn.num_slots:
                return
            if s > done:                 # a boundary entered: the reports received by then
                changed = self.apply_reports(t_meas)
                if changed.size:
                    self.request_remainder_replan(users_changed_reason(changed, self.reports.predictor.present))
            with self._cv:
                remainder = self.remainder_pending
            if remainder is not None:    # after a pending rescue, before routine windows
                try:
                    self.remainder(remainder, stop, publish, report)
                except Exception as exc:  # as for a window: a failed re-plan, never a dead thread
                    debug(traceback.format_exc())
                    try:
                        report(self._remainder_record(remainder[0], remainder[0] + 1, 0.0, 'failed',
                                                      f'{type(exc).__name__}: {exc}'))
                    except Exception:
                        debug(traceback.format_exc())
                with self._cv:
                    self.remainder_pending = None
                    done = max(done, s, self.odom_slot)   # routine windows resume at the next boundary
                self._handled(s)
                continue
            done = s
            action = replan_action(s, self.scn.num_slots, self.settings)
            if action == 'stop':
                if self.path is None and self.reports is None:   # no rescue, no user change can come
                    return
                self._handled(s)
                continue                 # a rescue may still come (the remainder down to one slot)
            if action == 'skip':
                self._handled(s)
                continue
            try:
                self.replan_once(s + 1, odom, t_meas, stop, publish, report)
            except Exception as exc:  # a replan error is a failed replan, never a dead thread
                debug(traceback.format_exc())
                try:   # nor may reporting it end the thread (a logger error did, once)
                    report(self._record(s + 1, 0.0, 'failed', f'{type(exc).__name__}: {exc}'))
                except Exception:
                    debug(traceback.format_exc())
            self._handled(s)

    def _handled(self, slot: int) -> None:
        with self._cv:
            self.handled_slot = max(self.handled_slot, slot)
            self._cv.notify_all()

    def replan_once(self, first: int, odom: Any, t_meas: float, stop: threading.Event,
                    publish: Callable[[Any], None], report: Callable[[ReplanReport], None]) -> None:
        """One replan for the boundary tau_first (module docstring); publishes or drops it."""
        from uav_dynamics_sim.conversions import state_from_odometry
        from .receding import predict_boundary, replan_window, revision_result, window_options
        t0 = time.monotonic()
        self.attempts += 1
        attempt, scn, cfg, pif = self.attempts, self.scn, self.settings, self.plan_in_force
        Ts = scn.slot_duration_s
        tau = first * Ts
        x_meas = state_from_odometry(self.model.name, odom)
        a_obs = self.disturbance_estimate(t_meas)
        x_pred = predict_boundary(self.model, pif, x_meas, t_meas, tau, Ts, self.K, cfg.prediction,
                                  float(scn.vehicle_params().integration_step_s), a_obs)
        a_ext = None
        if self.estimate:
            a_ext = a_obs if a_obs is not None else pif.external_accel   # none yet: the plan in force's
            self.external_accel = a_ext
        opts = window_options(self.options(), cfg.sqp_maxiter)
        users, weights = self.window_users(first, min(cfg.horizon_slots, scn.num_slots - first))
        res = replan_window(scn, self.model, pif, self.nominal, x_pred, first, cfg.horizon_slots, opts,
                            external_accel=a_ext, tail=self.tail, slot_users=users, slot_user_weights=weights)
        if cfg.extra_delay_s > 0 and cfg.delay_attempt in (0, attempt):
            self._hold_until(t_meas + cfg.extra_delay_s, stop)
        latency = time.monotonic() - t0
        if not res.success:
            report(self._record(first, latency, 'failed', res.message))
            return
        late = late_reason(self.plan_time(), cfg.deadline_margin_s, first, Ts)
        if late:
            report(self._record(first, latency, 'late', late))
            return
        with self._cv:
            if self.rescue_pending is not None:     # a rescue fired meanwhile: it has priority
                report(self._record(first, latency, 'late', 'a rescue re-plan was triggered during it: dropped'))
                return
        publish(revision_result(res.plan, self.model, scn))
        self._adopt(res.plan)
        wind = ('' if a_ext is None else
                f', external acceleration ({float(a_ext[0]):.2f}, {float(a_ext[1]):.2f}) m/s^2')
        report(self._record(first, latency, 'adopted', f'revision {res.plan.revision} from slot {first}: R_ave(window) '
                            f'{res.avg_rate:.4f}, terminal error {res.terminal_error_m:.3f} m ({res.terminal}), '
                            f'{res.nit} SQP iterations' + wind))

    def rescue(self, pending: tuple, stop: threading.Event, publish: Callable[[Any], None],
               report: Callable[[ReplanReport], None]) -> None:
        """One rescue re-plan of the remainder (module docstring) for the trigger ``pending``
        (trigger slot, plan time, reason, wall time): for the next boundary not yet entered, once
        more for the one after if late, never beyond the trigger slot + 2.  Latency: from the
        trigger's sample (a routine replan running then delays the start)."""
        s_trig, t_trig, why, t0 = pending
        self.rescue_counts['triggered'] += 1
        report(self._rescue_record(s_trig, s_trig + 1, 0.0, 'triggered', f'at t = {t_trig:.3f} s: {why}',
                                   event=dict(t=t_trig, reason=why)))
        first = self._remainder_attempts(s_trig, t0, stop, publish,
                                         lambda *a: report(self._rescue_record(s_trig, *a)))
        if first is not None:
            self._rearm(first)

    def remainder(self, pending: tuple, stop: threading.Event, publish: Callable[[Any], None],
                  report: Callable[[ReplanReport], None]) -> None:
        """One requested remainder re-plan (module docstring, "Users") for ``pending`` (request
        slot, plan time, reason, wall time): the rescue's remainder problem and boundary rules."""
        s_req, t_req, why, t0 = pending
        self.remainder_counts['requested'] += 1
        report(self._remainder_record(s_req, s_req + 1, 0.0, 'requested', f'at t = {t_req:.3f} s: {why}',
                                      event=dict(t=t_req, reason=why)))
        self._remainder_attempts(s_req, t0, stop, publish, lambda *a: report(self._remainder_record(s_req, *a)))

    def _remainder_attempts(self, s_trig: int, t0: float, stop: threading.Event, publish: Callable[[Any], None],
                            record: Callable[..., None]) -> Optional[int]:
        """The remainder for the next boundary not yet entered, once more for the one after if late,
        never beyond ``s_trig`` + 2; ``record(first, latency, outcome, message)`` reports the outcome.
        Returns the last boundary tried (None if stopped first)."""
        P = self.scn.num_slots
        tried = s_trig                              # a late attempt's boundary is not tried again
        while not stop.is_set():
            with self._cv:
                odom, t_meas = self.odom
                first = max(self.odom_slot, tried) + 1     # the next boundary not yet entered
            tried = first
            if first > s_trig + 2 or first >= P:
                why = (f'no boundary left within two slots of the trigger (slot {s_trig})' if first < P else
                       'no boundary left before the end of the mission')
                record(first, time.monotonic() - t0, 'late', why + '; the plan in force stays')
                return first
            outcome, message = self.rescue_once(first, odom, t_meas, publish)
            latency = time.monotonic() - t0
            if outcome != 'late' or first + 1 > s_trig + 2:
                record(first, latency, outcome, message)
                return first
        return None

    def rescue_once(self, first: int, odom: Any, t_meas: float, publish: Callable[[Any], None]) -> tuple[str, str]:
        """The remainder from the boundary tau_first: (outcome, message); publishes an adopted one."""
        from uav_dynamics_sim.conversions import state_from_odometry
        from .receding import predict_boundary, replan_window, revision_result, window_options
        scn, cfg, pif = self.scn, self.settings, self.plan_in_force
        Ts, P = scn.slot_duration_s, scn.num_slots
        tau = first * Ts
        x_meas = state_from_odometry(self.model.name, odom)
        a_obs = self.disturbance_estimate(t_meas)
        x_pred = predict_boundary(self.model, pif, x_meas, t_meas, tau, Ts, self.K, cfg.prediction,
                                  float(scn.vehicle_params().integration_step_s), a_obs)
        opts = self.options()
        far = unreachable_reason(x_pred[:2], scn.goal, scn.horizon_s - tau, scn.v_max, opts.terminal_tol_m)
        if far:
            return 'infeasible', f'remainder slots {first}-{P - 1} from the measured state: {far}'
        a_ext = (a_obs if a_obs is not None else pif.external_accel) if self.estimate else None
        self.apply_reports(t_meas)     # a change seen here is planned for now: no further request
        users, weights = self.window_users(first, P - first)
        res = replan_window(scn, self.model, pif, self.nominal, x_pred, first, P - first,
                            window_options(opts, cfg.sqp_maxiter), external_accel=a_ext, tail=self.tail,
                            slot_users=users, slot_user_weights=weights)
        if not res.success:     # a capped solve proves nothing: failed, not infeasible
            return 'failed', (f'no acceptable remainder plan within replan_sqp_maxiter {cfg.sqp_maxiter} '
                              f'iterations: {res.message}')
        late = late_reason(self.plan_time(), cfg.deadline_margin_s, first, Ts)
        if late:
            return 'late', late
        if a_ext is not None:
            self.external_accel = a_ext
        publish(revision_result(res.plan, self.model, scn))
        self._adopt(res.plan)
        return 'adopted', (f'revision {res.plan.revision} from slot {first}: remainder R_ave {res.avg_rate:.4f}, '
                           f'ends {res.terminal_error_m:.3f} m from p_F, {res.nit} SQP iterations')

    def _rearm(self, first: int) -> None:
        """The trigger may fire again ``holdoff_slots`` after the boundary tau_first (applied by
        the loop when it clears the pending rescue)."""
        self._rearm_t = (first + self.rescue_settings.holdoff_slots) * self.scn.slot_duration_s

    def _rescue_record(self, trigger_slot: int, first: int, latency: float, outcome: str, message: str,
                       event: Optional[dict] = None) -> ReplanReport:
        if outcome != 'triggered':
            self.rescue_counts[outcome] += 1
        self.rescue_events.append(dict(event or {}, outcome=outcome, trigger_slot=trigger_slot, first_slot=first,
                                       message=message))
        rev = self.plan_in_force.revision if self.plan_in_force is not None else 0
        return ReplanReport(first, latency, outcome, message, rev, dict(self.rescue_counts), kind='rescue',
                            trigger_slot=trigger_slot)

    def _remainder_record(self, request_slot: int, first: int, latency: float, outcome: str, message: str,
                          event: Optional[dict] = None) -> ReplanReport:
        if outcome != 'requested':
            self.remainder_counts[outcome] += 1
        self.remainder_events.append(dict(event or {}, outcome=outcome, request_slot=request_slot, first_slot=first,
                                          message=message))
        rev = self.plan_in_force.revision if self.plan_in_force is not None else 0
        return ReplanReport(first, latency, outcome, message, rev, dict(self.remainder_counts), kind='remainder',
                            trigger_slot=request_slot)

    # -- the users' reports (module docstring, "Users") ---------------------------------------------
    def hold_reports(self, receipt_sim_s: float, reports: Sequence[tuple]) -> None:
        """One isac/users message's reports (isac_common.validation.user_reports), received at sim
        time ``receipt_sim_s``: held until a replan's measurement reaches it (any thread)."""
        if self.reports is not None:
            self.reports.hold(receipt_sim_s, reports)

    def apply_reports(self, t_plan: float) -> np.ndarray:
        """Feed the user filters the reports received by plan time ``t_plan``; the ids of the users
        whose presence changed by them."""
        if self.reports is None:
            return np.zeros(0, int)
        return self.reports.apply(t_plan + SIM_TIME_OFFSET_S)

    def window_users(self, first_slot: int, num_slots: int) -> tuple[Optional[np.ndarray], Optional[np.ndarray]]:
        """(users (n, M, 2), weights (n, M)) of slots first_slot .. + num_slots - 1 for a window
        problem: the users predicted from the reports applied so far at each slot's midpoint (plan
        time), the scenario's weight rho_m or 0 for a user reported absent; a user never reported is
        where the scenario has it (its track's position on the window's clock, or its fixed one).
        Each part is None when it equals the scenario's (no reports yet: both), so that the window
        problem is then the scenario's, bit-identical."""
        scn = self.scn
        if self.reports is None or not num_slots:
            return None, None
        tracks = planning_users(scn, first_slot, num_slots)
        base = np.broadcast_to(np.asarray(scn.users, float), (num_slots, scn.num_users, 2)) if tracks is None else tracks
        rho = np.asarray(scn.user_weights, float)
        with self.reports.lock:
            pred = self.reports.predictor
            if not pred.has_reports:
                return None, None
            rows = [pred.world_at(t, base[i], rho) for i, t in enumerate(slot_mid_times(scn, first_slot, num_slots))]
        users = np.stack([r[0] for r in rows])
        weights = np.stack([r[1] for r in rows])
        return (None if np.array_equal(users, base) else users,
                None if np.array_equal(weights, np.broadcast_to(rho, weights.shape)) else weights)

    def request_remainder_replan(self, reason: str) -> None:
        """Ask for a re-plan of the whole remainder (module docstring, "Users"): what the remainder
        serves changed (the user set; the hook for a changed task set).  Served by the replan loop
        for the next boundary not yet entered; a request while one is pending joins it (one re-plan
        serves both).  Any thread."""
        with self._cv:
            if self.remainder_pending is None:
                slot = max(self.odom_slot, 0)
                t = self.odom[1] if self.odom is not None else 0.0
                self.remainder_pending = (slot, t, str(reason), time.monotonic())
            else:
                s_req, t_req, why, t0 = self.remainder_pending
                self.remainder_pending = (s_req, t_req, f'{why}; {reason}', t0)
            self._cv.notify_all()

    def _hold_until(self, t_plan: float, stop: threading.Event) -> None:
        """Wait until the vehicle's plan time reaches ``t_plan`` (or the horizon is over, or stop):
        the injected delay of ``extra_delay_s``, in plan time so that it is the same on any machine."""
        with self._cv:
            while (not stop.is_set() and self.odom_slot < self.scn.num_slots
                   and (self.odom is None or self.odom[1] < t_plan)):
                self._cv.wait(0.05)

    def _record(self, first: int, latency: float, outcome: str, message: str) -> ReplanReport:
        self.counts[outcome] += 1
        rev = self.plan_in_force.revision if self.plan_in_force is not None else 0
        return ReplanReport(first, latency, outcome, message, rev, dict(self.counts))
