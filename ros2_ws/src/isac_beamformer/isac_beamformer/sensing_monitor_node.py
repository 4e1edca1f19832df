"""The sensing monitor: from odometry and the beams in force, the received beam-pattern
gain (12) at every target and the user rates (11), at every odometry sample.

It measures the world: the rates are computed at the users' TRUE positions once the ground truth
``isac/world/users`` arrives (issue 26; each user's last true sample moved on with its velocity
to the odometry time, isac_common.slot_world.truth_at; an absent user has rate 0), at the
scenario's users before (and in graphs without a world node: the paper).  The planner and the
beamformer never read that topic.

Odometry and beams arrive on different topics; a sample whose slot has no beams yet is
held (bounded queue) until they arrive, so under the plant's lock-step every sample is
evaluated with the beams actually in force for its slot.

Sensing tasks (issue 26): the latched ``isac/sensing/tasks`` adds, at every sample, the gain (12) at
the points of every task other than task 0 of the set in force at the sample's time (the newest
stamped at or before it: a change may overtake samples waiting for their beams) whose effective
window contains that time
(BeamPatternGain.task_ids / task_gains_w / task_thresholds_w; gains_w stays the scenario's targets).

Every message is validated (isac_common.validation): beams must be finite, sized for the
scenario's M x N and N x N and name a slot of the scenario; odometry must have a valid stamp
and a finite position. A bad message is logged once per topic and dropped.
"""
from __future__ import annotations

import collections
import dataclasses

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node

from isac_beamformer import channel
from isac_beamformer.conversions import point, sensing_tasks_from_msg
from isac_common import topics, validation
from isac_common.errors import InputError
from isac_common.limits import declare_limits
from isac_common.qos import qos_for
from isac_common.units import ratio_db
from isac_common.scenario import load_scenario
from isac_common.slot_world import truth_at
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
        # the ground truth of the users (None until the world node speaks): per user its last
        # sample's sim time, presence, position and velocity
        self.truth: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.create_subscription(UserPositions, topics.WORLD_USERS, self.on_world_users, qos_for(topics.WORLD_USERS))
        # (plan time of the set's stamp, its added tasks): a sample is measured against the set in force at
        # its own time, not the newest (samples wait for their beams; a change can overtake them)
        self.task_sets: list[tuple[float, list]] = []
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
        if got is validation.DROPPED:
            return
        t, ids, present, xy, v = got
        if self.truth is None:
            M = self.scn.num_users
            self.truth = (np.full(M, t), np.ones(M, bool), np.array(self.scn.users, float), np.zeros((M, 2)))
            self.get_logger().info('ground truth of the users received: rates at their true positions')
        st, pr, pos, vel = self.truth
        newer = t >= st[ids]          # a late sample does not replace a newer one
        ids = ids[newer]
        st[ids], pr[ids], pos[ids], vel[ids] = t, present[newer], xy[newer], v[newer]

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
            self.task_sets.append((plan_time(msg.header.stamp), [t for t in tasks if t.task_id != 0]))
            self.task_sets.sort(key=lambda r: r[0])
            del self.task_sets[:-64]            # bounded: the sets a pending sample can still need

    def task_points(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(points (K, 2), thresholds (K,), task ids (K,)) of the added tasks required at plan time ``t``:
        those of the task set in force at ``t`` (the newest stamped at or before it) whose effective
        window contains ``t``."""
        dur = self.scn.slot_duration_s
        sets = [ks for stamp, ks in self.task_sets if stamp <= t + 1e-9]
        act = [k for k in (sets[-1] if sets else [])
               if k.effective_window(dur)[0] - 1e-9 <= t <= k.effective_window(dur)[1] + 1e-9]
        if not act:
            return np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=int)
        return (np.concatenate([k.points for k in act]), np.concatenate([k.thresholds_w for k in act]),
                np.concatenate([np.full(k.num_points, k.task_id) for k in act]))

    def evaluate(self, msg: Odometry) -> None:
        slot = self.slot_of(msg)
        w, gd = self.beams[slot]
        pos = np.array([[msg.pose.pose.position.x, msg.pose.pose.position.y]])
        gains = channel.beam_pattern_gains(pos, w[None], gd[None], self.scn)[0]
        if self.truth is None:
            rates = channel.user_rates(pos, w[None], gd[None], self.scn)[0]
        else:
            st, pr, xy, v = self.truth
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            users, present = truth_at(np.array([t]), st[None], pr[None], xy[None], v[None])
            rates = channel.user_rates_at(pos, w[None], gd[None], self.scn, users, present)[0]
        th = self.scn.gain_thresholds_w
        with np.errstate(divide='ignore'):
            margins = ratio_db(gains, th)
        where = point(pos[0, 0], pos[0, 1], self.scn.altitude)
        g = BeamPatternGain(header=msg.header, uav_position=where, gains_w=gains.tolist(),
                            thresholds_w=th.tolist(), min_margin_db=float(np.min(margins)),
                            violated=bool(np.any(gains < th)), slot=slot)
        g.header.frame_id = 'map'
        pts, tth, ids = self.task_points(plan_time(msg.header.stamp))
        if len(pts):
            # (12) reads only the points from the scenario: an unvalidated copy (finite points: conversions)
            tg = channel.beam_pattern_gains(pos, w[None], gd[None], dataclasses.replace(self.scn, targets=pts))[0]
            g.task_ids, g.task_gains_w, g.task_thresholds_w = [int(i) for i in ids], tg.tolist(), tth.tolist()
        self.gain_pub.publish(g)
        r = CommRates(header=g.header, uav_position=where, user_rates=rates.tolist(),
                      weighted_sum_rate=float(np.dot(self.scn.user_weights, rates)), slot=slot)
        self.rate_pub.publish(r)


def main(args: list[str] | None = None) -> None:
    run_node(SensingMonitor, args=args)


if __name__ == '__main__':
    main()
