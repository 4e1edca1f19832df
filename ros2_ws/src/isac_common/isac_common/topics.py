"""Topic and service names of the mission graph, with their types and QoS kinds: the one place
they are written.  The table is the contract of docs/ARCHITECTURE.md ("Topics and services").

QoS kinds: ``latched`` = RELIABLE + TRANSIENT_LOCAL, depth 1 on both ends (a late joiner gets the
last message); ``reliable`` = RELIABLE + VOLATILE with a deep queue; ``best_effort`` (``/clock``,
as rclpy's time source publishes and expects).  :mod:`isac_common.qos` turns a kind into an rclpy
profile; this module imports nothing from ROS so that pure modules (the recorder's plan, the bag
analysis) can use it.
"""
from __future__ import annotations

from dataclasses import dataclass

LATCHED, RELIABLE, BEST_EFFORT = 'latched', 'reliable', 'best_effort'

SCENARIO = '/isac/scenario'
PLANNER_STATUS = '/isac/planner/status'
PLAN_CONTROL_PROFILE = '/isac/plan/control_profile'
PLAN_WAYPOINTS = '/isac/plan/waypoints'
PLAN_PATH = '/isac/plan/path'
PLAN_BEAMFORMING = '/isac/plan/beamforming'
CLOCK = '/clock'
ODOMETRY = '/uav/odometry'
CONTROL = '/uav/control'
FLIGHT_STATUS = '/uav/flight_status'
DISTURBANCE_ESTIMATE = '/uav/disturbance_estimate'
BEAMFORMING = '/isac/beamforming'
BEAM_PATTERN_GAIN = '/isac/sensing/beam_pattern_gain'
COMM_RATES = '/isac/comm/rates'
MARKERS = '/isac/markers'

# Channels of the live view's Foxglove WebSocket server (isac_live; not ROS topics): besides every
# topic above with its ROS 2 schema, the scene and paths (foxglove.SceneUpdate), the vehicle pose
# (foxglove.FrameTransform) and plottable JSON channels.
LIVE_SCENE = '/isac/live/scene'
LIVE_PATHS = '/isac/live/paths'
LIVE_TF = '/isac/live/tf'
LIVE_PLANNER_PROGRESS = '/isac/live/planner_progress'
LIVE_SENSING_MARGIN = '/isac/live/sensing_margin'
LIVE_STATUS = '/isac/live/status'

SOLVE_BEAMFORMING = '/isac_beamformer/solve'
SOLVE_BEAMFORMING_TYPE = 'isac_msgs/srv/SolveBeamforming'

# Queue depth of the reliable streams: deep enough that a loaded machine drops nothing.
STREAM_DEPTH = 1000


@dataclass(frozen=True)
class Topic:
    """One topic of the contract: name, type (``pkg/msg/Type``) and QoS kind."""

    name: str
    msgtype: str
    kind: str


MISSION_TOPICS: tuple[Topic, ...] = (
    Topic(SCENARIO, 'isac_msgs/msg/Scenario', LATCHED),
    Topic(PLANNER_STATUS, 'isac_msgs/msg/PlannerStatus', RELIABLE),
    Topic(PLAN_CONTROL_PROFILE, 'isac_msgs/msg/ControlProfile', LATCHED),
    Topic(PLAN_WAYPOINTS, 'isac_msgs/msg/Waypoints', LATCHED),
    Topic(PLAN_PATH, 'nav_msgs/msg/Path', LATCHED),
    Topic(PLAN_BEAMFORMING, 'isac_msgs/msg/BeamformingSchedule', LATCHED),
    Topic(CLOCK, 'rosgraph_msgs/msg/Clock', BEST_EFFORT),
    Topic(ODOMETRY, 'nav_msgs/msg/Odometry', RELIABLE),
    Topic(CONTROL, 'isac_msgs/msg/ControlInput', RELIABLE),
    Topic(FLIGHT_STATUS, 'isac_msgs/msg/FlightStatus', LATCHED),
    Topic(DISTURBANCE_ESTIMATE, 'isac_msgs/msg/DisturbanceEstimate', RELIABLE),
    Topic(BEAMFORMING, 'isac_msgs/msg/SlotBeamforming', RELIABLE),
    Topic(BEAM_PATTERN_GAIN, 'isac_msgs/msg/BeamPatternGain', RELIABLE),
    Topic(COMM_RATES, 'isac_msgs/msg/CommRates', RELIABLE),
)
BY_NAME: dict[str, Topic] = {t.name: t for t in MISSION_TOPICS}
# The visualizer's scene (isac_bringup; latched with a deeper writer history, isac_common.qos.SCENE_QOS).
MARKERS_TOPIC = Topic(MARKERS, 'visualization_msgs/msg/MarkerArray', LATCHED)
# Every topic the product publishes (what the live view serves with its ROS 2 schema).
PRODUCT_TOPICS: tuple[Topic, ...] = MISSION_TOPICS + (MARKERS_TOPIC,)


def register(topic: Topic) -> None:
    """Add a topic to the contract table (used by packages that own an optional topic)."""
    BY_NAME[topic.name] = topic
