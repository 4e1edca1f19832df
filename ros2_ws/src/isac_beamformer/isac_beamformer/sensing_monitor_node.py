"""The sensing monitor: from odometry and the beams in force, the received beam-pattern
gain (12) at every target and the user rates (11), at every odometry sample (:mod:`.measurement`:
at the users' true positions once ``isac/world/users`` arrives; the gains at the points of the
sensing tasks in force).

Odometry and beams arrive on different topics; a sample whose slot has no beams yet is
held (bounded queue) until they arrive, so under the plant's lock-step every sample is
evaluated with the beams actually in force for its slot.

Every message is validated (isac_common.validation): beams must be finite, sized for the
scenario's M x N and N x N and name a slot of the scenario; odometry must have a valid stamp
and a finite position. A bad message is logged once per topic and dropped.
"""
from __future__ import annotations

import collections

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from isac_beamformer.conversions import sensing_tasks_from_msg
from isac_beamformer.measurement import Measurement
from isac_common import topics, validation
from isac_common.errors import InputError
from isac_common.limits import declare_limits
from isac_common.qos import qos_for
from isac_common.scenario import load_scenario
from isac_msgs.msg import BeamPatternGain, CommRates, SensingTasks, SlotBeamforming, UserPositions
from isac_common.node_runtime import run_node
from isac_common.simtime import plan_time, slot_of


class SensingMonitor(Node):
    def __init__(self) -> None:
        super().__init__('sensing_monitor')
        self.declare_parameter('scenario', 'paper', ParameterDescriptor(
            description='shipped scenario name or path (thresholds, targets, users)', read_only=True))
        self.declare_parameter('max_pending', 2000, ParameterDescriptor(
            description='odometry samples held while their slot has no beams yet'))
        try:
            self.limits = declare_limits(self)
            self.scn = load_scenario(self.get_parameter('scenario').value, limits=self.limits)
            if int(self.get_parameter('max_pending').value) < 1:
                raise InputError('max_pending must be >= 1')
        except InputError as exc:
            raise SystemExit(f'sensing_monitor: {exc}')
        self.drops = validation.DropLog(self.get_logger(), self.get_namespace())
        self.beams: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.pending: collections.deque[Odometry] = collections.deque(
            maxlen=int(self.get_parameter('max_pending').value))
        # one output per odometry sample: deep reliable queues so that a slow subscriber
        # (the recorder) loses nothing in a burst
        self.gain_pub = self.create_publisher(BeamPatternGain, topics.BEAM_PATTERN_GAIN, qos_for(topics.BEAM_PATTERN_GAIN))
        self.rate_pub = self.create_publisher(CommRates, topics.COMM_RATES, qos_for(topics.COMM_RATES))
        self.create_subscription(SlotBeamforming, topics.BEAMFORMING, self.on_beams, qos_for(topics.BEAMFORMING))
        self.create_subscription(Odometry, topics.ODOMETRY, self.on_odometry, qos_for(topics.ODOMETRY))
        self.measurement = Measurement(self.scn)   # the users' ground truth and the task sets heard
        self.create_subscription(UserPositions, topics.WORLD_USERS, self.on_world_users, qos_for(topics.WORLD_USERS))
        self.create_subscription(SensingTasks, topics.SENSING_TASKS, self.on_tasks, qos_for(topics.SENSING_TASKS))
        self.get_logger().info(f'sensing_monitor ready: J={self.scn.num_targets} targets, '
                               f'M={self.scn.num_users} users')

    def slot_of(self, msg: Odometry) -> int:
        return slot_of(plan_time(msg.header.stamp), self.scn.slot_duration_s, self.scn.num_slots)

    def on_beams(self, msg: SlotBeamforming) -> None:
        beams = self.drops.admit(topics.BEAMFORMING, validation.slot_beams, msg, self.scn.num_antennas,
                                 self.scn.num_users, self.scn.num_slots, self.limits)
        if beams is validation.DROPPED:
            return
        w, gd = beams
        self.beams[int(msg.slot)] = (w, gd)
        while self.pending and self.slot_of(self.pending[0]) in self.beams:
            self.evaluate(self.pending.popleft())

    def on_world_users(self, msg: UserPositions) -> None:
        got = self.drops.admit(topics.WORLD_USERS, validation.user_positions, msg, self.scn.num_users, self.limits)
        if got is not validation.DROPPED and self.measurement.take_truth(got):
            self.get_logger().info('ground truth of the users received: rates at their true positions')

    def on_odometry(self, msg: Odometry) -> None:
        if self.drops.admit(topics.ODOMETRY, validation.odometry_position, msg) is validation.DROPPED:
            return
        if self.slot_of(msg) in self.beams and not self.pending:
            self.evaluate(msg)
        else:
            self.pending.append(msg)

    def on_tasks(self, msg: SensingTasks) -> None:
        tasks = self.drops.admit(topics.SENSING_TASKS, sensing_tasks_from_msg, msg, self.scn,
                                 self.limits.max_targets * self.scn.num_slots)
        if tasks is not validation.DROPPED:
            self.measurement.take_tasks(plan_time(msg.header.stamp), tasks)

    def evaluate(self, msg: Odometry) -> None:
        slot = self.slot_of(msg)
        gain, rates = self.measurement.measure(msg, slot, *self.beams[slot])
        self.gain_pub.publish(gain)
        self.rate_pub.publish(rates)


def main(args: list[str] | None = None) -> None:
    run_node(SensingMonitor, args=args)


if __name__ == '__main__':
    main()
