"""The plant's plan and flight, without rclpy (the plant node wires it): the initial plan's waypoints
and profile taken in either order and paired by stamp (:class:`.plan_adoption.PlanIntake`), the
flight it defines (:func:`.conversions.flight_from_plan` of its :class:`isac_common.plan.Plan`) flown in a thread of its own
(:func:`.flight_loop.run_flight`: lock-step on the slots' beams, real-time pacing), plan revisions
paired and adopted at their slot boundary or refused (:mod:`.plan_adoption`), and the flight's
statuses (waiting, flying, complete, aborted) with their log lines.  One mission per plant run."""
from __future__ import annotations

import threading
import time
from typing import Any, Callable, Optional

from isac_common.plan import plan_from_messages
from isac_common.simtime import slot_of
from uav_dynamics_sim.conversions import Flight, completion, flight_from_plan, validate_profile, validate_waypoints
from uav_dynamics_sim.flight_loop import BeamGate, Pacer, run_flight
from uav_dynamics_sim.plan_adoption import Adoptions, PlanIntake, RevisionIntake
from uav_dynamics_sim.plant import PlantSimulator
from uav_dynamics_sim.plant_params import PlantConfig


class PlantFlight:
    """``pv`` reads the node's parameters, ``publish_sample(sim)`` / ``publish_status(state, t, err,
    message, sim)`` publish, ``beams_present()`` says whether a beamformer publishes in the graph
    (else lock-step waits for nothing), ``log`` is the node's logger."""

    def __init__(self, cfg: PlantConfig, pv: Callable[[str], Any], publish_sample: Callable[[PlantSimulator], None],
                 publish_status: Callable[..., None], beams_present: Callable[[], bool], log: Any) -> None:
        self.cfg, self.pv, self.log = cfg, pv, log
        self.publish_sample, self.publish_status, self.beams_present = publish_sample, publish_status, beams_present
        self.pacer = Pacer(float(pv('real_time_factor')))
        self.plan, self.beams = PlanIntake(float(pv('profile_wait_s'))), BeamGate()
        self.intake, self.adoptions = RevisionIntake(), Adoptions()
        self.thread: Optional[threading.Thread] = None
        self.stop_event = threading.Event()

    # -- plan intake: waypoints and profile in either order, paired by stamp ----------------------
    def on_profile(self, msg: Any) -> bool:
        """A (latched) control profile; True if it completes the waiting plan (start it now)."""
        reason = validate_profile(msg)
        if reason:
            self.log.error(f'rejected control profile: {reason}')
        elif msg.revision > 0:
            self.on_revision('profile', msg)
        else:
            completes = self.plan.take_profile(msg)
            if completes is None:
                self.log.warning('control profile ignored: already flying/flown a plan')
            elif completes:
                return True
            elif self.plan.state == 'waiting':
                self.log.info('control profile received; waiting for its plan')
        return False

    def on_waypoints(self, msg: Any) -> bool:
        """The (latched) waypoints; True if they are the plan now waiting for its profile (poll
        :meth:`try_start` until it is due)."""
        reason = validate_waypoints(msg) if msg.revision > 0 or self.plan.state == 'waiting' else ''
        if msg.revision > 0:
            if reason:
                self.log.error(f'rejected plan revision {msg.revision}: {reason}')
            else:
                self.on_revision('waypoints', msg)
        elif self.plan.state != 'waiting':
            self.log.warning(f'second plan rejected: the plant is {self.plan.state} (one mission per plant run)')
        elif reason:
            self.reject_plan(reason)
        else:
            self.plan.take_waypoints(msg)
            if not self.plan.matched:
                self.log.info('plan received; waiting for its control profile')
            return True
        return False

    def reject_plan(self, reason: object) -> None:
        self.log.error(f'rejected plan: {reason}')
        self.publish_status('waiting', 0.0, float('nan'), f'rejected plan: {reason}')

    def try_start(self) -> bool:
        """Fly the plan if it is due (its profile in, or the wait over); True once it was due (flying,
        or refused and waiting for another plan), False while it is not."""
        plan = self.plan.due()
        if plan is None:
            return False
        wp, profile = plan
        if profile is None:
            self.log.warning('no control profile with the plan\'s stamp arrived: flying the waypoints')
        cfg = self.cfg
        try:
            flight = flight_from_plan(plan_from_messages(wp, profile), cfg.params, cfg.gains,
                                      bool(self.pv('use_feedforward')))
            sim = PlantSimulator(flight.x0, cfg.params, flight.tracker, cfg.disturbances, t0=flight.t0,
                                 physics_rate_hz=float(self.pv('physics_rate_hz')),
                                 saturate=bool(self.pv('rotor_saturation')))
        except ValueError as exc:
            self.reject_plan(exc)
            self.plan.state = 'waiting'
            return True
        self.plan.state = 'flying'
        self.log.info(f'flying scheme {wp.scheme} {flight.description}')
        self.thread = threading.Thread(target=self.fly, args=(sim, flight), daemon=True)
        self.thread.start()
        return True

    # -- plan revisions ------------------------------------------------------------------------
    def on_revision(self, kind: str, msg: Any) -> None:
        if not self.pv('follow_revisions'):
            return
        if self.plan.state != 'flying':
            self.log.warning(f'plan revision {msg.revision} ignored: the plant is {self.plan.state}')
            return
        try:
            ready = self.intake.ready(kind, msg, self.cfg.params, bool(self.pv('use_feedforward')))
        except ValueError as exc:
            self.log.error(str(exc))
            return
        if ready is not None:
            self.adoptions.add(ready)

    def adopt_revisions(self, sim: PlantSimulator, t_rel: float, slot_dur: float) -> None:
        item, refused = self.adoptions.due(t_rel, slot_dur)
        for r in refused:
            self.log.warning(f'plan revision {r.revision} refused: it arrived after the boundary '
                             f'of slot {r.first_slot} (t = {r.first_slot * slot_dur:.3f} s) was entered')
        if item is None:
            return
        t_switch = self.adoptions.adopt(sim.tracker, item, slot_dur)
        rev, first = item.revision, item.first_slot
        self.log.info(f'adopted plan revision {rev} at t = {t_switch:.3f} s (start of slot {first})')
        self.publish_status('flying', t_rel, float('nan'), f'flying plan revision {rev} from slot {first}', sim)

    # -- flight --------------------------------------------------------------------------------
    def fly(self, sim: PlantSimulator, flight: Flight) -> None:
        try:
            self._fly(sim, flight.horizon_s)
        except Exception as exc:  # report, never die silently
            self.log.error(f'flight aborted: {type(exc).__name__}: {exc}')
            self.plan.state = 'aborted'
            self.publish_status('aborted', sim.t - flight.t0, float('nan'), f'{type(exc).__name__}: {exc}', sim)

    def _fly(self, sim: PlantSimulator, horizon: float) -> None:
        scn, lock = self.cfg.scenario, bool(self.pv('lock_step'))
        slot_dur = scn.slot_duration_s
        wall0, t0 = time.monotonic(), sim.t

        def before_step(t_rel: float) -> None:
            if lock:
                self.wait_for_beams(slot_of(t_rel, slot_dur, scn.num_slots))
            if self.adoptions.pending:
                self.adopt_revisions(sim, t_rel, slot_dur)

        self.publish_status('flying', 0.0, float('nan'), f'flying {horizon:.1f} s', sim)
        if not run_flight(sim, horizon, slot_dur, before_step=before_step, publish=lambda: self.publish_sample(sim),
                          pacer=self.pacer, stop=self.stop_event, decimation=int(self.pv('odometry_decimation'))):
            return
        err, msg = completion(sim, scn.goal, time.monotonic() - wall0, self.adoptions)
        self.plan.state = 'complete'
        self.publish_status('complete', sim.t - t0, err, msg, sim)
        self.log.info(msg)

    def wait_for_beams(self, slot: int) -> None:
        if not self.beams_present():
            return                                    # no beamformer in this graph: nothing to wait for
        timeout = float(self.pv('lock_step_timeout_s'))
        if not self.beams.wait(slot, timeout, self.stop_event):
            self.log.warning(f'lock-step: no beams for slot {slot} within {timeout:.0f} s; flying on')

    def stop(self) -> None:
        self.stop_event.set()
        if self.thread is not None:
            self.thread.join(2.0)
