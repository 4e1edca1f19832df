"""The plant node: the simulated quadrotor (:mod:`.plant`) flying the latched plan on sim time
(paper Fig. 7, "the process of obtaining the actual trajectory").  Thin wiring: the plan, its
flight and the revisions are :mod:`.plant_flight`; the messages :mod:`.conversions`; the
parameters :mod:`.plant_params`.

``/isac/plan/waypoints`` and ``/isac/plan/control_profile`` are latched, so they arrive in either
order: the plant pairs them by header stamp and, once the waypoints are in, waits up to
``profile_wait_s`` for the matching profile (a 6-DoF one becomes the feed-forward), then flies
in a thread of its own, publishing ``/clock``, ``/uav/odometry``, ``/uav/control`` and the
latched ``/uav/flight_status`` (with the time in rotor saturation), stamped in sim time.
``real_time_factor`` applies to a running flight (on-set callback); every other parameter is
read-only.  Plan revisions (``revision`` > 0) are adopted at their slot boundary or refused.
"""
from __future__ import annotations

from typing import Optional

from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from isac_common import topics, validation
from isac_common.limits import declare_limits
from isac_common.node_runtime import declare, run_node
from isac_common.qos import qos_for
from isac_msgs.msg import ControlInput, ControlProfile, FlightStatus, SlotBeamforming, Waypoints
from uav_dynamics_sim.conversions import flight_status_msg, sample_msgs
from uav_dynamics_sim.plant import PlantSimulator
from uav_dynamics_sim.plant_flight import PlantFlight
from uav_dynamics_sim.plant_params import PlantConfig, parameters, real_time_factor_error


class PlantNode(Node):
    def __init__(self) -> None:
        super().__init__('plant')
        pv = declare(self, parameters())
        try:
            self.limits = declare_limits(self)
            cfg = PlantConfig.from_params(pv, self.limits)
        except (OSError, ValueError) as exc:   # ScenarioError, InputError: ValueErrors
            raise SystemExit(f'plant: {exc}')
        self.scenario = cfg.scenario
        self.flight = PlantFlight(cfg, pv, self.publish_sample, self.publish_status,
                                  lambda: self.count_publishers(topics.BEAMFORMING) > 0, self.get_logger())
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self.pending_timer = None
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
                reason = real_time_factor_error(p.value)
                if reason:
                    return SetParametersResult(successful=False, reason=reason)
                self.flight.pacer.set_rate(p.value)
        return SetParametersResult(successful=True)

    def on_shutdown(self) -> None:
        self.flight.stop()

    # -- plan intake (plant_flight): waypoints and profile in either order, paired by stamp ------
    def on_profile(self, msg: ControlProfile) -> None:
        if self.flight.on_profile(msg):
            self.try_start()

    def on_waypoints(self, msg: Waypoints) -> None:
        if self.flight.on_waypoints(msg):
            self.pending_timer = self.create_timer(0.05, self.try_start)
            self.try_start()

    def try_start(self) -> None:
        if self.flight.try_start():
            self.destroy_timer(self.pending_timer)

    def on_beams(self, msg: SlotBeamforming) -> None:
        scn = self.scenario     # a hostile slot index (say 4e9) must not release the lock-step of every slot
        if self.drops.admit(topics.BEAMFORMING, validation.slot_beams, msg, scn.num_antennas, scn.num_users,
                            scn.num_slots, self.limits) is validation.DROPPED:
            return
        self.flight.beams.release(int(msg.slot))

    # -- flight outputs --------------------------------------------------------------------------
    def publish_sample(self, sim: PlantSimulator) -> None:
        clock, odom, control = sample_msgs(sim, self.scenario.altitude)
        self.clock_pub.publish(clock)
        self.odom_pub.publish(odom)
        if control is not None:
            self.control_pub.publish(control)

    def publish_status(self, state: str, t: float, err: float, message: str,
                       sim: Optional[PlantSimulator] = None) -> None:
        wp = self.flight.plan.waypoints
        horizon = float(wp.t[-1] - wp.t[0]) if wp else 0.0
        self.status_pub.publish(flight_status_msg(state, t, err, message, horizon, self.flight.adoptions, sim))


def main(args: Optional[list[str]] = None) -> None:
    run_node(PlantNode, args=args)


if __name__ == '__main__':
    main()
