"""The plant node: the simulated 6-DoF quadrotor (36) with the cascaded PID tracker, flying
the latched plan on sim time (paper Fig. 7, "the process of obtaining the actual trajectory").

It waits for ``/isac/plan/waypoints`` (and the matching ``/isac/plan/control_profile``: a
6-DoF profile becomes the tracker's feed-forward), starts at the plan's initial state, and
flies the horizon in a thread of its own, publishing ``/clock``, ``/uav/odometry``,
``/uav/control`` and the latched ``/uav/flight_status``, stamped in sim time
(``isac_common.simtime``: plan time 0 is sim time 1 s).

Odometry: pose in ``map`` (ENU, z = altitude), orientation from (roll, pitch, yaw) ZYX;
twist.linear is the ENU velocity and twist.angular the Euler-angle rates (the model's
state (33)), both in ``map`` axes (child_frame_id ``base_link`` names the vehicle).

Lock-step (parameter ``lock_step``): the plant enters slot n only once the beams in force
for slot n are on ``/isac/beamforming``, so online-beamforming runs do not depend on the
machine's speed.
"""
from __future__ import annotations

import math
import threading
import time
from typing import Optional

import numpy as np
from builtin_interfaces.msg import Time
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from isac_msgs.msg import ControlInput, ControlProfile, FlightStatus, SlotBeamforming, Waypoints
from uav_dynamics_sim.tracker import (CascadedPidTracker, Disturbances, PlantSimulator,
                                      Reference, TrackerGains, plan_from_profile)
from isac_common import topics
from isac_common.qos import qos_for
from isac_common.node_runtime import run_node
from isac_common.simtime import slot_of, stamp_ns
from isac_common.vehicle import VehicleParams



def stamp(t_plan: float) -> Time:
    ns = stamp_ns(t_plan)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def validate_waypoints(msg: Waypoints) -> str:
    """Empty string if the plan can be flown, else why not."""
    n = len(msg.t)
    if n < 2:
        return f'plan has {n} points; at least 2 are needed'
    for name in ('position', 'velocity', 'acceleration', 'attitude'):
        k = len(getattr(msg, name))
        if k not in (0, n) or (name == 'position' and k != n):
            return f'plan field {name} has {k} entries for {n} times'
    t = np.asarray(msg.t, dtype=float)
    if not np.all(np.isfinite(t)):
        return 'plan times contain NaN or inf'
    if not np.all(np.diff(t) > 0):
        i = int(np.argmin(np.diff(t)))
        return f'plan times are not strictly increasing (t[{i}]={t[i]}, t[{i + 1}]={t[i + 1]})'
    for name in ('position', 'velocity', 'acceleration', 'attitude'):
        values = np.array([[v.x, v.y, v.z] for v in getattr(msg, name)], dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(values)):
            return f'plan field {name} contains NaN or inf'
    return ''


def validate_profile(msg: ControlProfile) -> str:
    if msg.model not in ('3dof', '6dof', 'none'):
        return f"control profile model {msg.model!r} is not '3dof', '6dof' or 'none'"
    if msg.model == '6dof':
        p = len(msg.slot_times) - 1
        if p < 1 or len(msg.values) != 3 * p or msg.num_controls != 3:
            return (f'6dof control profile: {len(msg.slot_times)} slot times, {len(msg.values)} values, '
                    f'num_controls {msg.num_controls} (expected P+1, 3P, 3)')
        if len(msg.initial_state) != 10:
            return f'6dof control profile: initial_state has {len(msg.initial_state)} values, expected 10'
    for name in ('slot_times', 'values', 'initial_state'):
        if not all(math.isfinite(v) for v in getattr(msg, name)):
            return f'control profile {name} contains NaN or inf'
    if len(msg.slot_times) > 1 and not all(b > a for a, b in zip(msg.slot_times, msg.slot_times[1:])):
        return 'control profile slot_times are not strictly increasing'
    return ''


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy)


class PlantNode(Node):
    def __init__(self) -> None:
        super().__init__('plant')
        d = self.declare_parameter
        d('scenario', 'paper', ParameterDescriptor(
            description='scenario name or YAML (vehicle parameters, altitude, goal)', read_only=True))
        d('real_time_factor', 0.0, ParameterDescriptor(
            description='sim seconds per wall second; 0 = as fast as possible'))
        d('control_rate_hz', 100.0, ParameterDescriptor(description='tracker rate [Hz]', read_only=True))
        d('odometry_decimation', 1, ParameterDescriptor(
            description='publish odometry every n-th control period'))
        d('lock_step', False, ParameterDescriptor(
            description='enter each slot only once its beams are on /isac/beamforming'))
        d('lock_step_timeout_s', 120.0, ParameterDescriptor(
            description='wall seconds to wait for a slot beams before flying on with a warning'))
        d('use_feedforward', True, ParameterDescriptor(
            description='use a 6-DoF control profile as feed-forward (scheme P2)'))
        d('wind_force_n', [0.0, 0.0], ParameterDescriptor(description='constant wind force (x, y) [N]'))
        d('gust_std_n', 0.0, ParameterDescriptor(description='gust force std [N] (Ornstein-Uhlenbeck)'))
        d('gust_tau_s', 2.0, ParameterDescriptor(description='gust correlation time [s]'))
        d('odom_pos_std_m', 0.0, ParameterDescriptor(description='odometry position noise std [m]'))
        d('odom_vel_std_mps', 0.0, ParameterDescriptor(description='odometry velocity noise std [m/s]'))
        d('motor_tau_s', 0.0, ParameterDescriptor(description='first-order motor lag time constant [s]'))
        d('seed', 0, ParameterDescriptor(description='seed of the disturbances'))
        from isac_common.scenario import ScenarioError, load_scenario
        try:
            self.scenario = load_scenario(self.get_parameter('scenario').value)
            self.params: VehicleParams = self.scenario.vehicle_params()
            self.disturbances = Disturbances(
                wind_force_n=tuple(self.get_parameter('wind_force_n').value),
                gust_std_n=float(self.get_parameter('gust_std_n').value),
                gust_tau_s=float(self.get_parameter('gust_tau_s').value),
                odom_pos_std_m=float(self.get_parameter('odom_pos_std_m').value),
                odom_vel_std_mps=float(self.get_parameter('odom_vel_std_mps').value),
                motor_tau_s=float(self.get_parameter('motor_tau_s').value),
                seed=int(self.get_parameter('seed').value))
            self.gains = TrackerGains(rate_hz=float(self.get_parameter('control_rate_hz').value))
        except (ScenarioError, OSError, ValueError) as exc:
            raise SystemExit(f'plant: {exc}')
        self.state = 'waiting'
        self.profile: Optional[ControlProfile] = None
        self.waypoints: Optional[Waypoints] = None
        self.beams_slot = -1
        self.beams_cv = threading.Condition()
        self.flight_thread: Optional[threading.Thread] = None
        self.stop_event = threading.Event()
        self.clock_pub = self.create_publisher(Clock, topics.CLOCK, qos_for(topics.CLOCK))
        # Deep reliable queues: a fast sim-time flight publishes in bursts, and a recorder or
        # monitor that falls behind must not lose samples.
        self.odom_pub = self.create_publisher(Odometry, topics.ODOMETRY, qos_for(topics.ODOMETRY))
        self.control_pub = self.create_publisher(ControlInput, topics.CONTROL, qos_for(topics.CONTROL))
        self.status_pub = self.create_publisher(FlightStatus, topics.FLIGHT_STATUS, qos_for(topics.FLIGHT_STATUS))
        self.create_subscription(ControlProfile, topics.PLAN_CONTROL_PROFILE, self.on_profile, qos_for(topics.PLAN_CONTROL_PROFILE))
        self.create_subscription(Waypoints, topics.PLAN_WAYPOINTS, self.on_waypoints, qos_for(topics.PLAN_WAYPOINTS))
        self.create_subscription(SlotBeamforming, topics.BEAMFORMING, self.on_beams, qos_for(topics.BEAMFORMING))
        self.pending_timer = None
        self.publish_status('waiting', 0.0, float('nan'), 'waiting for a plan on /isac/plan/waypoints')
        self.get_logger().info('plant ready: waiting for a plan')

    def on_shutdown(self) -> None:
        self.stop_event.set()
        if self.flight_thread is not None:
            self.flight_thread.join(2.0)

    # -- plan intake -------------------------------------------------------------------
    def on_profile(self, msg: ControlProfile) -> None:
        reason = validate_profile(msg)
        if reason:
            self.get_logger().error(f'rejected control profile: {reason}')
            return
        if self.state != 'waiting':
            self.get_logger().warning('control profile ignored: already flying/flown a plan')
            return
        self.profile = msg

    def on_waypoints(self, msg: Waypoints) -> None:
        if self.state != 'waiting':
            self.get_logger().warning(f'second plan rejected: the plant is {self.state} '
                                      '(one mission per plant run)')
            return
        reason = validate_waypoints(msg)
        if reason:
            self.get_logger().error(f'rejected plan: {reason}')
            self.publish_status('waiting', 0.0, float('nan'), f'rejected plan: {reason}')
            return
        self.waypoints = msg
        # The planner publishes the profile first; transient_local delivery order across
        # topics is not guaranteed, so give a matching profile a moment to arrive.
        self.state = 'starting'
        self.pending_deadline = time.monotonic() + 2.0
        self.pending_timer = self.create_timer(0.05, self.try_start)

    def profile_matches(self) -> bool:
        p, w = self.profile, self.waypoints
        return p is not None and w is not None and p.header.stamp == w.header.stamp

    def try_start(self) -> None:
        if not self.profile_matches() and time.monotonic() < self.pending_deadline:
            return
        self.destroy_timer(self.pending_timer)
        profile = self.profile if self.profile_matches() else None
        try:
            sim, horizon = self.build_simulation(self.waypoints, profile)
        except ValueError as exc:
            self.get_logger().error(f'rejected plan: {exc}')
            self.publish_status('waiting', 0.0, float('nan'), f'rejected plan: {exc}')
            self.state = 'waiting'
            return
        self.state = 'flying'
        self.flight_thread = threading.Thread(target=self.fly, args=(sim, horizon), daemon=True)
        self.flight_thread.start()

    def build_simulation(self, wp: Waypoints, profile: Optional[ControlProfile]) -> tuple[PlantSimulator, float]:
        t = np.asarray(wp.t, dtype=float)
        pos = np.array([[p.x, p.y] for p in wp.position])
        vel = np.array([[v.x, v.y] for v in wp.velocity]) if wp.velocity else None
        acc = np.array([[a.x, a.y] for a in wp.acceleration]) if wp.acceleration else None
        att = np.array([[a.x, a.y, a.z] for a in wp.attitude]) if wp.attitude else None
        ff = None
        if profile is not None and profile.model == '6dof' and self.get_parameter('use_feedforward').value:
            values = np.asarray(profile.values).reshape(-1, 3)
            step = profile.integration_step_s or self.params.integration_step_s
            ff, reference = plan_from_profile(profile.slot_times, values, profile.initial_state,
                                              self.params, integration_step_s=step)
            x0 = np.asarray(profile.initial_state, dtype=float)
            self.get_logger().info(f'flying scheme {wp.scheme} with 6-DoF feed-forward '
                                   f'({len(values)} slots)')
        else:
            has_att = att is not None and np.any(att != 0.0)
            reference = Reference(t, pos, vel, acc, att if has_att else None)
            if profile is not None and profile.model == '3dof' and len(profile.initial_state) == 4:
                s = np.asarray(profile.initial_state, dtype=float)
                a0 = att[0] if has_att else np.zeros(3)
                x0 = np.array([s[0], s[1], s[2], s[3], a0[0], a0[1], a0[2], 0.0, 0.0, 0.0])
            elif profile is not None and profile.model == '6dof':
                x0 = np.asarray(profile.initial_state, dtype=float)
            else:
                x0 = np.array([pos[0, 0], pos[0, 1], 0, 0, 0, 0, 0, 0, 0, 0], dtype=float)  # at rest
            self.get_logger().info(f'flying scheme {wp.scheme} with PID tracking only')
        tracker = CascadedPidTracker(self.params, self.gains, reference, ff, yaw_hold=None)
        sim = PlantSimulator(x0, self.params, tracker, self.disturbances, t0=float(t[0]))
        return sim, float(t[-1] - t[0])

    def on_beams(self, msg: SlotBeamforming) -> None:
        with self.beams_cv:
            self.beams_slot = max(self.beams_slot, int(msg.slot))
            self.beams_cv.notify_all()

    # -- flight ------------------------------------------------------------------------
    def fly(self, sim: PlantSimulator, horizon: float) -> None:
        try:
            self._fly(sim, horizon)
        except Exception as exc:  # report, never die silently
            self.get_logger().error(f'flight aborted: {type(exc).__name__}: {exc}')
            self.state = 'aborted'
            self.publish_status('aborted', sim.t, float('nan'), f'{type(exc).__name__}: {exc}')

    def _fly(self, sim: PlantSimulator, horizon: float) -> None:
        n_steps = int(round(horizon / sim.period))
        slot_dur = self.scenario.slot_duration_s
        rtf = float(self.get_parameter('real_time_factor').value)
        lock = bool(self.get_parameter('lock_step').value)
        lock_timeout = float(self.get_parameter('lock_step_timeout_s').value)
        decim = max(1, int(self.get_parameter('odometry_decimation').value))
        wall0 = time.monotonic()
        t0 = sim.t
        self.publish_status('flying', 0.0, float('nan'), f'flying {horizon:.1f} s')
        self.publish_sample(sim)
        for k in range(n_steps):
            if self.stop_event.is_set():
                return
            t_rel = sim.t - t0
            slot = slot_of(t_rel, slot_dur, self.scenario.num_slots)
            if lock:
                self.wait_for_beams(slot, lock_timeout)
            sim.step()
            if rtf > 0:
                ahead = (sim.t - t0) / rtf - (time.monotonic() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
            at_boundary = abs((sim.t - t0) / slot_dur - round((sim.t - t0) / slot_dur)) < 1e-9
            if (k + 1) % decim == 0 or k + 1 == n_steps or at_boundary:   # lock-step needs boundaries
                self.publish_sample(sim)
            if not np.all(np.isfinite(sim.x)):
                raise FloatingPointError(f'state became non-finite at t={sim.t:.2f} s')
        err = float(np.hypot(*(sim.x[:2] - self.scenario.goal)))
        self.state = 'complete'
        self.publish_status('complete', sim.t - t0, err,
                            f'flight complete: final position error {err:.3f} m; '
                            f'wall {time.monotonic() - wall0:.1f} s')
        self.get_logger().info(f'flight complete: final position error {err:.3f} m '
                               f'({n_steps} steps in {time.monotonic() - wall0:.1f} s wall)')

    def wait_for_beams(self, slot: int, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        with self.beams_cv:
            while self.beams_slot < slot and not self.stop_event.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    self.get_logger().warning(f'lock-step: no beams for slot {slot} within {timeout:.0f} s; '
                                              'flying on')
                    self.beams_slot = slot
                    return
                self.beams_cv.wait(min(left, 0.5))

    def publish_sample(self, sim: PlantSimulator) -> None:
        x = sim.x
        st = stamp(sim.t)
        self.clock_pub.publish(Clock(clock=st))
        odom = Odometry()
        odom.header.stamp = st
        odom.header.frame_id = 'map'
        odom.child_frame_id = 'base_link'
        odom.pose.pose.position.x = float(x[0])
        odom.pose.pose.position.y = float(x[1])
        odom.pose.pose.position.z = float(self.scenario.altitude)
        qx, qy, qz, qw = euler_to_quaternion(x[4], x[5], x[6])
        o = odom.pose.pose.orientation
        o.x, o.y, o.z, o.w = qx, qy, qz, qw
        odom.twist.twist.linear.x = float(x[2])
        odom.twist.twist.linear.y = float(x[3])
        odom.twist.twist.angular.x = float(x[7])
        odom.twist.twist.angular.y = float(x[8])
        odom.twist.twist.angular.z = float(x[9])
        self.odom_pub.publish(odom)
        out = sim.last_output
        if out is not None:
            u = np.asarray(out.u, dtype=float)
            ctrl = ControlInput(model='6dof', values=u.tolist(),
                                rotor_speeds_squared=sim.model.rotor_speeds_squared(x, u).tolist(),
                                saturated=bool(any(out.saturated)))
            ctrl.header.stamp = st
            ctrl.header.frame_id = 'base_link'
            self.control_pub.publish(ctrl)

    def publish_status(self, state: str, t: float, err: float, message: str) -> None:
        msg = FlightStatus(state=state, t=float(t), final_position_error_m=float(err), message=message)
        msg.horizon_s = float(self.waypoints.t[-1] - self.waypoints.t[0]) if self.waypoints else 0.0
        msg.header.stamp = stamp(t)
        msg.header.frame_id = 'map'
        self.status_pub.publish(msg)


def main(args: Optional[list[str]] = None) -> None:
    run_node(PlantNode, args=args)


if __name__ == '__main__':
    main()
