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

import math

from nav_msgs.msg import Odometry, Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.node import Node
from visualization_msgs.msg import MarkerArray

from isac_common import topics
from isac_common.node_runtime import run_node
from isac_common.qos import SCENE_QOS, qos_for
from isac_common.scenario import ScenarioError, load_scenario
from isac_msgs.msg import BeamPatternGain, CommRates, SlotBeamforming, UserPositions

from isac_analysis import beam_map as bm
from . import markers as mk
from .scene_inputs import SceneInputs, stamp_ns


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
        self.inputs = SceneInputs(self.scn, float(p('update_period_s').value))   # scene_inputs: what is held
        self.truth_warned = False
        self.published = 0
        self.pub = self.create_publisher(MarkerArray, topics.MARKERS, SCENE_QOS)
        for typ, name, cb in ((Path, topics.PLAN_PATH, self.on_path),
                              (Odometry, topics.ODOMETRY, self.inputs.take_odometry),
                              (SlotBeamforming, topics.BEAMFORMING, self.on_beams),
                              (BeamPatternGain, topics.BEAM_PATTERN_GAIN, self.on_gain),
                              (CommRates, topics.COMM_RATES, self.inputs.take_rates),
                              (UserPositions, topics.WORLD_USERS, self.on_truth)):
            self.create_subscription(typ, name, cb, qos_for(name))
        self.publish(mk.SceneState())
        self.get_logger().info(f'visualizer ready: {topics.MARKERS} in frame {mk.FRAME}, grid '
                               f'{self.grid.shape[1]} x {self.grid.shape[0]} cells of {self.grid.cell_m:g} m')

    # -- inputs ----------------------------------------------------------------------------
    def on_path(self, msg: Path) -> None:
        ignored = self.inputs.take_path(msg)
        if ignored:
            self.get_logger().warning(ignored)
        elif not self.inputs.flying:
            self.publish(mk.SceneState(stamp_ns=stamp_ns(msg.header.stamp), path_xyz=self.inputs.path))

    def on_truth(self, msg: UserPositions) -> None:
        ignored = self.inputs.take_truth(msg)
        if ignored and not self.truth_warned:   # once: a stream of bad truth must not flood the log
            self.get_logger().warning(ignored)
            self.truth_warned = True

    def on_beams(self, msg: SlotBeamforming) -> None:
        ignored = self.inputs.take_beams(msg)
        if ignored:
            self.get_logger().warning(ignored)
            return
        pending = self.inputs.take_pending()
        if pending is not None:
            self.show(pending)

    def on_gain(self, msg: BeamPatternGain) -> None:
        p = msg.uav_position
        if not (math.isfinite(p.x) and math.isfinite(p.y) and math.isfinite(p.z)):
            self.get_logger().warning('ignoring a beam-pattern gain sample with a non-finite position')
            return
        if self.inputs.due(msg):
            self.show(msg)

    # -- output ----------------------------------------------------------------------------
    def show(self, g: BeamPatternGain) -> None:
        if self.publish(self.inputs.scene(g)):
            self.inputs.shown(g)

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
