"""``isac_bringup visualizer``: the mission scene as ``/isac/markers`` (visualization_msgs/
MarkerArray, latched, frame ``map``) for RViz and Foxglove, live and in every mission bag.

    ./isac run isac_bringup visualizer --ros-args -p scenario:=quick [-p update_period_s:=0.5]
        [-p grid_cell_m:=10.0] [-p grid_margin_m:=60.0]

Inputs (all from the mission contract, so it also works on ``isac bag play`` of any bag):
``/isac/plan/path``, ``/uav/odometry``, ``/isac/beamforming`` (beams in force),
``/isac/sensing/beam_pattern_gain`` and ``/isac/comm/rates``. A complete scene
(:func:`isac_bringup.markers.scene_markers`) is published when a BeamPatternGain sample
enters a new slot, when ``update_period_s`` of sim time has passed since the last one, and on
a new plan; before the flight, the scenario and the plan alone. Each array carries the
gain sample's header stamp, and shows that sample: its target gains (green / red against
Theta_th), its UAV position, the beams of its slot, the odometry and rates of the same stamp.

Why a node of its own and not the sensing monitor: the monitor is on the measurement path
(one gain and rate per odometry sample, which the metrics integrate) and must never fall
behind; the scene is heavier (a ground grid of eq. (12) gains, ~100 kB arrays), optional,
and can be restarted or tuned without touching what is measured. Its inputs are topics every
bag holds, so replaying an old bag through it draws that mission too.
"""
from __future__ import annotations

import collections
import math
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

from isac_beamformer.conversions import beams_from_msg
from isac_common import topics
from isac_common.node_runtime import run_node
from isac_common.qos import SCENE_QOS, qos_for
from isac_common.scenario import ScenarioError, load_scenario
from isac_common.simtime import plan_time
from isac_msgs.msg import BeamPatternGain, CommRates, SlotBeamforming, UserPositions

from . import beam_map as bm
from . import markers as mk

_KEEP = 400   # odometry / rates samples kept to pair with a gain sample of the same stamp


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


class Visualizer(Node):
    def __init__(self) -> None:
        super().__init__('visualizer')
        d = ParameterDescriptor
        self.declare_parameter('scenario', 'paper', d(description='shipped scenario name or path', read_only=True))
        self.declare_parameter('update_period_s', 0.5, d(
            description='sim time between scene updates within a slot [s] (each new slot and plan updates too)'))
        self.declare_parameter('grid_cell_m', bm.DEFAULT_CELL_M, d(description='ground grid cell [m]', read_only=True))
        self.declare_parameter('grid_margin_m', bm.DEFAULT_MARGIN_M, d(
            description='grid margin around users, targets, start and goal [m]', read_only=True))
        p = self.get_parameter
        try:
            self.scn = load_scenario(p('scenario').value)
            self.grid = bm.scenario_grid(self.scn, float(p('grid_cell_m').value), float(p('grid_margin_m').value))
        except (ScenarioError, OSError, ValueError) as exc:
            raise SystemExit(f'visualizer: {exc}')
        self.period = float(p('update_period_s').value)
        self.path: np.ndarray | None = None
        self.beams: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.odom: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
        self.rates: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
        # the ground truth (measurement, as the monitor's): stamp -> (positions (M, 2), present (M,)),
        # each user carried forward from its last sample
        self.truth: collections.OrderedDict[int, tuple[np.ndarray, np.ndarray]] = collections.OrderedDict()
        self.truth_now = (np.asarray(self.scn.users, float)[:, :2].copy(), np.ones(self.scn.num_users, bool))
        self.truth_warned = False
        self.last_slot: int | None = None
        self.last_t = -math.inf
        self.plan_dirty = False
        self.pending: BeamPatternGain | None = None
        self.flying = False
        self.published = 0
        self.pub = self.create_publisher(MarkerArray, topics.MARKERS, SCENE_QOS)
        self.create_subscription(Path, topics.PLAN_PATH, self.on_path, qos_for(topics.PLAN_PATH))
        self.create_subscription(Odometry, topics.ODOMETRY, self.on_odometry, qos_for(topics.ODOMETRY))
        self.create_subscription(SlotBeamforming, topics.BEAMFORMING, self.on_beams, qos_for(topics.BEAMFORMING))
        self.create_subscription(BeamPatternGain, topics.BEAM_PATTERN_GAIN, self.on_gain,
                                 qos_for(topics.BEAM_PATTERN_GAIN))
        self.create_subscription(CommRates, topics.COMM_RATES, self.on_rates, qos_for(topics.COMM_RATES))
        self.create_subscription(UserPositions, topics.WORLD_USERS, self.on_truth, qos_for(topics.WORLD_USERS))
        self.publish(mk.SceneState())
        self.get_logger().info(f'visualizer ready: {topics.MARKERS} in frame {mk.FRAME}, grid '
                               f'{self.grid.shape[1]} x {self.grid.shape[0]} cells of {self.grid.cell_m:g} m')

    # -- inputs ----------------------------------------------------------------------------
    def on_path(self, msg: Path) -> None:
        pts = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z] for q in msg.poses], float)
        if len(pts) < 2 or not np.all(np.isfinite(pts)):
            self.get_logger().warning(f'ignoring a plan path of {len(pts)} poses (need >= 2 finite)')
            return
        self.path = pts.reshape(-1, 3)
        if self.flying:
            self.plan_dirty = True   # shown with the next gain sample
        else:
            self.publish(mk.SceneState(stamp_ns=_ns(msg.header.stamp), path_xyz=self.path))

    def on_odometry(self, msg: Odometry) -> None:
        o = msg.pose.pose.orientation
        q = np.array([o.x, o.y, o.z, o.w], float)
        if np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3:
            self._keep(self.odom, _ns(msg.header.stamp), q)

    def on_rates(self, msg: CommRates) -> None:
        self._keep(self.rates, _ns(msg.header.stamp), np.asarray(msg.user_rates, float))

    def on_truth(self, msg: UserPositions) -> None:
        ids, xy = list(msg.user_ids), np.array([[p.x, p.y] for p in msg.positions], float).reshape(-1, 2)
        M = self.scn.num_users
        if not (len(ids) == len(msg.present) == len(xy)) or any(not 0 <= i < M for i in ids) \
                or len(set(ids)) != len(ids) or not np.all(np.isfinite(xy)):
            if not self.truth_warned:   # once: a stream of bad truth must not flood the log
                self.get_logger().warning(f'ignoring ground truth that does not fit the scenario\'s {M} users')
                self.truth_warned = True
            return
        pos, present = (a.copy() for a in self.truth_now)
        pos[ids], present[ids] = xy, np.asarray(msg.present, bool)
        self.truth_now = (pos, present)
        self._keep(self.truth, _ns(msg.header.stamp), self.truth_now)

    def _truth_at(self, stamp: int) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """The newest truth sample at or before ``stamp`` (else the oldest held); None without any."""
        if not self.truth:
            return None, None
        before = [k for k in self.truth if k <= stamp]
        return self.truth[max(before)] if before else next(iter(self.truth.values()))

    def on_beams(self, msg: SlotBeamforming) -> None:
        try:
            w, gd = beams_from_msg(msg)
            if w.shape != (self.scn.num_users, self.scn.num_antennas):
                raise ValueError(f'beams for M={w.shape[0]}, N={w.shape[1]}')
        except ValueError as exc:
            self.get_logger().warning(f'ignoring malformed beams for slot {msg.slot}: {exc}')
            return
        self.beams[int(msg.slot)] = (w, gd)
        if self.pending is not None and int(self.pending.slot) in self.beams:
            pending, self.pending = self.pending, None
            self.show(pending)

    def on_gain(self, msg: BeamPatternGain) -> None:
        p = msg.uav_position
        if not (math.isfinite(p.x) and math.isfinite(p.y) and math.isfinite(p.z)):
            self.get_logger().warning('ignoring a beam-pattern gain sample with a non-finite position')
            return
        self.flying = True
        slot, t = int(msg.slot), plan_time(msg.header.stamp)
        due = slot != self.last_slot or t >= self.last_t + self.period - 1e-9 or self.plan_dirty
        if not due:
            return
        if slot not in self.beams:
            self.pending = msg   # drawn when the slot's beams arrive (topics are not ordered)
            return
        self.show(msg)

    # -- output ----------------------------------------------------------------------------
    @staticmethod
    def _keep(store: collections.OrderedDict, key: int, value: np.ndarray) -> None:
        store[key] = value
        while len(store) > _KEEP:
            store.popitem(last=False)

    @staticmethod
    def _match(store: collections.OrderedDict, key: int) -> np.ndarray | None:
        if key in store:
            return store[key]
        return next(reversed(store.values())) if store else None

    def show(self, g: BeamPatternGain) -> None:
        stamp = _ns(g.header.stamp)
        slot = int(g.slot)
        state = mk.SceneState(
            stamp_ns=stamp, path_xyz=self.path,
            uav_xyz=np.array([g.uav_position.x, g.uav_position.y, g.uav_position.z], float),
            uav_quat_xyzw=self._match(self.odom, stamp), t_plan=plan_time(g.header.stamp), slot=slot,
            target_gains_w=np.asarray(g.gains_w, float), thresholds_w=np.asarray(g.thresholds_w, float),
            user_rates=self._match(self.rates, stamp), beams=self.beams.get(slot))
        state.users_xy, state.users_present = self._truth_at(stamp)
        if self.publish(state):
            self.last_slot, self.last_t, self.plan_dirty = slot, plan_time(g.header.stamp), False

    def publish(self, state: mk.SceneState) -> bool:
        try:
            array = mk.scene_markers(self.scn, self.grid, state)
        except (ValueError, IndexError, FloatingPointError) as exc:   # a bad sample must not end the node
            self.get_logger().warning(f'scene not drawn: {type(exc).__name__}: {exc}')
            return False
        self.pub.publish(array)
        self.published += 1
        return True

    def on_shutdown(self) -> None:
        self.get_logger().info(f'visualizer: {self.published} scene updates published on {topics.MARKERS}')


def main(args: list[str] | None = None) -> None:
    run_node(Visualizer, args=args)


if __name__ == '__main__':
    main()
