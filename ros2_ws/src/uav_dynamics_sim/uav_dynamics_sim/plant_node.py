"""The plant node: the simulated quadrotor (:mod:`.plant`) flying the latched plan on sim time
(paper Fig. 7, "the process of obtaining the actual trajectory").  Thin wiring: the plan's
validation, its flight and the messages are :mod:`.conversions`; the flight loop (lock-step,
pacing) :mod:`.flight_loop`; plan revisions :mod:`.plan_adoption`.

``/isac/plan/waypoints`` and ``/isac/plan/control_profile`` are latched, so they arrive in either
order: the plant pairs them by header stamp and, once the waypoints are in, waits up to
``profile_wait_s`` for the matching profile (a 6-DoF one becomes the feed-forward), then flies
in a thread of its own, publishing ``/clock``, ``/uav/odometry``, ``/uav/control`` and the
latched ``/uav/flight_status`` (with the time in rotor saturation), stamped in sim time.
``real_time_factor`` applies to a running flight (on-set callback); every other parameter is
read-only.  Plan revisions (``revision`` > 0) are adopted at their slot boundary or refused.
"""
from __future__ import annotations

import threading
import time
from typing import Optional

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from isac_msgs.msg import ControlInput, ControlProfile, FlightStatus, SlotBeamforming, Waypoints
from uav_dynamics_sim.controller import TrackerGains
from uav_dynamics_sim.conversions import (Flight, completion, flight_from_plan, flight_status_msg, sample_msgs,
                                          validate_profile, validate_waypoints)
from uav_dynamics_sim.disturbances import Disturbances
from uav_dynamics_sim.flight_loop import BeamGate, Pacer, run_flight
from uav_dynamics_sim.plan_adoption import Adoptions, PlanIntake, RevisionIntake
from uav_dynamics_sim.plant import PlantSimulator
from isac_common import topics, validation
from isac_common.node_runtime import run_node
from isac_common.qos import qos_for
from isac_common.simtime import slot_of


def _ro(text: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, read_only=True)


class PlantNode(Node):
    def __init__(self) -> None:
        super().__init__('plant')
        self.declare_parameter('scenario', 'paper', _ro('scenario name or YAML (vehicle, altitude, goal)'))
        self.declare_parameter('real_time_factor', 2.0, ParameterDescriptor(
            description='sim seconds per wall second (0: as fast as possible); applies to a running flight'))
        self.declare_parameter('control_rate_hz', 100.0, _ro('controller rate [Hz], command held in between'))
        self.declare_parameter('physics_rate_hz', 1000.0, _ro('RK4 rate of the vehicle physics [Hz]'))
        self.declare_parameter('rotor_saturation', True, _ro('clamp every rotor to [0, xi_max^2]'))
        self.declare_parameter('odometry_decimation', 1, _ro('publish odometry every n-th control period'))
        self.declare_parameter('lock_step', True, _ro('enter each slot only once its beams are published'))
        self.declare_parameter('lock_step_timeout_s', 120.0, _ro('wall s to wait for a slot\'s beams'))
        self.declare_parameter('profile_wait_s', 10.0, _ro('wall s to wait for the plan\'s control profile'))
        self.declare_parameter('use_feedforward', True, _ro('fly a 6-DoF control profile as feed-forward'))
        self.declare_parameter('follow_revisions', True, _ro(
            'adopt plan revisions (receding-horizon replans) at their slot boundary; false: fly the initial '
            'plan only (an open-loop reference flight)'))
        self.declare_parameter('wind_force_n', [0.0, 0.0], _ro('constant wind force (x, y) [N]'))
        self.declare_parameter('gust_std_n', 0.0, _ro('gust force std [N] (Ornstein-Uhlenbeck)'))
        self.declare_parameter('gust_tau_s', 2.0, _ro('gust correlation time [s]'))
        self.declare_parameter('odom_pos_std_m', 0.0, _ro('odometry position noise std [m]'))
        self.declare_parameter('odom_vel_std_mps', 0.0, _ro('odometry velocity noise std [m/s]'))
        self.declare_parameter('motor_tau_s', 0.0, _ro('first-order motor lag time constant [s]'))
        self.declare_parameter('seed', 0, _ro('seed of the disturbances'))
        for name, default, text in TrackerGains.parameters():    # tracker.*: one home, TrackerGains
            self.declare_parameter(name, default, _ro(text))
        from isac_common.limits import declare_limits
        from isac_common.scenario import ScenarioError, load_scenario
        pv = lambda name: self.get_parameter(name).value  # noqa: E731
        try:
            self.limits = declare_limits(self)
            self.scenario = load_scenario(pv('scenario'), limits=self.limits)
            self.params = self.scenario.vehicle_params()
            self.disturbances = Disturbances.from_params(pv)
            self.gains = TrackerGains.from_params(pv, float(pv('control_rate_hz')))
            PlantSimulator(np.zeros(10), self.params, None, physics_rate_hz=float(pv('physics_rate_hz')))
        except (ScenarioError, OSError, ValueError) as exc:
            raise SystemExit(f'plant: {exc}')
        self.pacer = Pacer(float(pv('real_time_factor')))
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.plan, self.pending_timer = PlanIntake(float(pv('profile_wait_s'))), None
        self.beams = BeamGate()
        self.flight_thread: Optional[threading.Thread] = None
        self.stop_event = threading.Event()
        self.intake, self.adoptions = RevisionIntake(), Adoptions()
        self.drops = validation.DropLog(self.get_logger(), self.get_namespace())  # bad: logged once a topic
        pub = lambda typ, name: self.create_publisher(typ, name, qos_for(name))  # noqa: E731
        self.clock_pub, self.odom_pub = pub(Clock, topics.CLOCK), pub(Odometry, topics.ODOMETRY)
        self.control_pub, self.status_pub = pub(ControlInput, topics.CONTROL), pub(FlightStatus, topics.FLIGHT_STATUS)
        for typ, name, cb in ((ControlProfile, topics.PLAN_CONTROL_PROFILE, self.on_profile),
                              (Waypoints, topics.PLAN_WAYPOINTS, self.on_waypoints),
                              (SlotBeamforming, topics.BEAMFORMING, self.on_beams)):
            self.create_subscription(typ, name, cb, qos_for(name))
        self.publish_status('waiting', 0.0, float('nan'), 'waiting for a plan on /isac/plan/waypoints')
        self.get_logger().info('plant ready: waiting for a plan')

    def on_set_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == 'real_time_factor':
                if not isinstance(p.value, float) or not p.value >= 0.0:
                    return SetParametersResult(successful=False, reason='real_time_factor must be a float >= 0')
                self.pacer.set_rate(p.value)
        return SetParametersResult(successful=True)

    def on_shutdown(self) -> None:
        self.stop_event.set()
        if self.flight_thread is not None:
            self.flight_thread.join(2.0)

    # -- plan intake (plan_adoption): waypoints and profile in either order, paired by stamp ------
    def on_profile(self, msg: ControlProfile) -> None:
        reason = validate_profile(msg)
        if reason:
            self.get_logger().error(f'rejected control profile: {reason}')
        elif msg.revision > 0:
            self.on_revision('profile', msg)
        else:
            completes = self.plan.take_profile(msg)
            if completes is None:
                self.get_logger().warning('control profile ignored: already flying/flown a plan')
            elif completes:
                self.try_start()
            elif self.plan.state == 'waiting':
                self.get_logger().info('control profile received; waiting for its plan')

    def on_waypoints(self, msg: Waypoints) -> None:
        reason = validate_waypoints(msg) if msg.revision > 0 or self.plan.state == 'waiting' else ''
        if msg.revision > 0:
            if reason:
                self.get_logger().error(f'rejected plan revision {msg.revision}: {reason}')
            else:
                self.on_revision('waypoints', msg)
        elif self.plan.state != 'waiting':
            self.get_logger().warning(f'second plan rejected: the plant is {self.plan.state} '
                                      '(one mission per plant run)')
        elif reason:
            self.reject_plan(reason)
        else:
            self.plan.take_waypoints(msg)
            if not self.plan.matched:
                self.get_logger().info('plan received; waiting for its control profile')
            self.pending_timer = self.create_timer(0.05, self.try_start)
            self.try_start()

    def reject_plan(self, reason: object) -> None:
        self.get_logger().error(f'rejected plan: {reason}')
        self.publish_status('waiting', 0.0, float('nan'), f'rejected plan: {reason}')

    def try_start(self) -> None:
        plan = self.plan.due()
        if plan is None:
            return
        self.destroy_timer(self.pending_timer)
        wp, profile = plan
        if profile is None:
            self.get_logger().warning('no control profile with the plan\'s stamp arrived: flying the waypoints')
        try:
            flight = flight_from_plan(wp, profile, self.params, self.gains,
                                      bool(self.get_parameter('use_feedforward').value))
            sim = PlantSimulator(flight.x0, self.params, flight.tracker, self.disturbances, t0=flight.t0,
                                 physics_rate_hz=float(self.get_parameter('physics_rate_hz').value),
                                 saturate=bool(self.get_parameter('rotor_saturation').value))
        except ValueError as exc:
            self.reject_plan(exc)
            self.plan.state = 'waiting'
            return
        self.plan.state = 'flying'
        self.get_logger().info(f'flying scheme {wp.scheme} {flight.description}')
        self.flight_thread = threading.Thread(target=self.fly, args=(sim, flight), daemon=True)
        self.flight_thread.start()

    # -- plan revisions (plan_adoption) ------------------------------------------------------------
    def on_revision(self, kind: str, msg) -> None:
        if not self.get_parameter('follow_revisions').value:
            return
        if self.plan.state != 'flying':
            self.get_logger().warning(f'plan revision {msg.revision} ignored: the plant is {self.plan.state}')
            return
        try:
            ready = self.intake.ready(kind, msg, self.params, bool(self.get_parameter('use_feedforward').value))
        except ValueError as exc:
            self.get_logger().error(str(exc))
            return
        if ready is not None:
            self.adoptions.add(ready)

    def adopt_revisions(self, sim: PlantSimulator, t_rel: float, slot_dur: float) -> None:
        item, refused = self.adoptions.due(t_rel, slot_dur)
        for r in refused:
            self.get_logger().warning(f'plan revision {r.revision} refused: it arrived after the boundary '
                                      f'of slot {r.first_slot} (t = {r.first_slot * slot_dur:.3f} s) was entered')
        if item is None:
            return
        t_switch = self.adoptions.adopt(sim.tracker, item, slot_dur)
        rev, first = item.revision, item.first_slot
        self.get_logger().info(f'adopted plan revision {rev} at t = {t_switch:.3f} s (start of slot {first})')
        self.publish_status('flying', t_rel, float('nan'), f'flying plan revision {rev} from slot {first}', sim)

    def on_beams(self, msg: SlotBeamforming) -> None:
        scn = self.scenario     # a hostile slot index (say 4e9) must not release the lock-step of every slot
        if self.drops.admit(topics.BEAMFORMING, validation.slot_beams, msg, scn.num_antennas, scn.num_users,
                            scn.num_slots, self.limits) is validation.DROPPED:
            return
        self.beams.release(int(msg.slot))

    # -- flight (flight_loop) ----------------------------------------------------------------------
    def fly(self, sim: PlantSimulator, flight: Flight) -> None:
        try:
            self._fly(sim, flight.horizon_s)
        except Exception as exc:  # report, never die silently
            self.get_logger().error(f'flight aborted: {type(exc).__name__}: {exc}')
            self.plan.state = 'aborted'
            self.publish_status('aborted', sim.t - flight.t0, float('nan'), f'{type(exc).__name__}: {exc}', sim)

    def _fly(self, sim: PlantSimulator, horizon: float) -> None:
        scn, lock = self.scenario, bool(self.get_parameter('lock_step').value)
        slot_dur = scn.slot_duration_s
        wall0, t0 = time.monotonic(), sim.t

        def before_step(t_rel: float) -> None:
            if lock:
                self.wait_for_beams(slot_of(t_rel, slot_dur, scn.num_slots))
            if self.adoptions.pending:
                self.adopt_revisions(sim, t_rel, slot_dur)

        self.publish_status('flying', 0.0, float('nan'), f'flying {horizon:.1f} s', sim)
        if not run_flight(sim, horizon, slot_dur, before_step=before_step, publish=lambda: self.publish_sample(sim),
                          pacer=self.pacer, stop=self.stop_event,
                          decimation=int(self.get_parameter('odometry_decimation').value)):
            return
        err, msg = completion(sim, scn.goal, time.monotonic() - wall0, self.adoptions)
        self.plan.state = 'complete'
        self.publish_status('complete', sim.t - t0, err, msg, sim)
        self.get_logger().info(msg)

    def wait_for_beams(self, slot: int) -> None:
        if self.count_publishers(topics.BEAMFORMING) == 0:
            return                                    # no beamformer in this graph: nothing to wait for
        timeout = float(self.get_parameter('lock_step_timeout_s').value)
        if not self.beams.wait(slot, timeout, self.stop_event):
            self.get_logger().warning(f'lock-step: no beams for slot {slot} within {timeout:.0f} s; flying on')

    def publish_sample(self, sim: PlantSimulator) -> None:
        clock, odom, control = sample_msgs(sim, self.scenario.altitude)
        self.clock_pub.publish(clock)
        self.odom_pub.publish(odom)
        if control is not None:
            self.control_pub.publish(control)

    def publish_status(self, state: str, t: float, err: float, message: str,
                       sim: Optional[PlantSimulator] = None) -> None:
        wp = self.plan.waypoints
        horizon = float(wp.t[-1] - wp.t[0]) if wp else 0.0
        self.status_pub.publish(flight_status_msg(state, t, err, message, horizon, self.adoptions, sim))


def main(args: Optional[list[str]] = None) -> None:
    run_node(PlantNode, args=args)


if __name__ == '__main__':
    main()
