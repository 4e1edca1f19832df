"""Topic and service names of the mission graph, with their types and QoS kinds: the one place
they are written.  The table is the contract of docs/ARCHITECTURE.md ("Topics and services").

QoS kinds: ``latched`` = RELIABLE + TRANSIENT_LOCAL, depth 1 on both ends (a late joiner gets the
last message); ``reliable`` = RELIABLE + VOLATILE with a deep queue; ``best_effort`` (``clock``,
as rclpy's time source publishes and expects).  :mod:`isac_common.qos` turns a kind into an rclpy
profile; this module imports nothing from ROS so that pure modules (the recorder's plan, the bag
analysis) can use it.

Names are relative (no leading slash): each node resolves them against its namespace (rclpy
does), so a graph started under a namespace (``isac mission --namespace uav1``) publishes
``/uav1/isac/scenario`` and two graphs share a ROS domain without a message crossing.  The clock
too: every graph has a plant of its own, whose lock-stepped sim time is the graph's (``/clock`` at
``/``, ``/uav1/clock`` under ``/uav1``; the mission remaps rclpy's time source, which listens on
``/clock``, to it).
What needs the fully qualified name (the recorder's topic list, bag analysis, the CLI verbs, the
live view, tests) asks :func:`qualified`; in the root namespace ``/`` it is ``/`` + the name, the
names every bag recorded before namespaces holds.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

ROOT = '/'
# A ROS namespace (rcl's rules): '/' or '/'-separated tokens of letters, digits and '_', no token
# starting with a digit, no empty token, no trailing '/'.
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')
MAX_NAMESPACE_LENGTH = 200   # rmw's limit on a fully qualified name is 255; leave room for the topic

LATCHED, RELIABLE, BEST_EFFORT = 'latched', 'reliable', 'best_effort'

SCENARIO = 'isac/scenario'
PLANNER_STATUS = 'isac/planner/status'
PLAN_CONTROL_PROFILE = 'isac/plan/control_profile'
PLAN_WAYPOINTS = 'isac/plan/waypoints'
PLAN_PATH = 'isac/plan/path'
PLAN_BEAMFORMING = 'isac/plan/beamforming'
CLOCK = 'clock'
ODOMETRY = 'uav/odometry'
CONTROL = 'uav/control'
FLIGHT_STATUS = 'uav/flight_status'
DISTURBANCE_ESTIMATE = 'uav/disturbance_estimate'
BEAMFORMING = 'isac/beamforming'
BEAM_PATTERN_GAIN = 'isac/sensing/beam_pattern_gain'
COMM_RATES = 'isac/comm/rates'
MARKERS = 'isac/markers'
# A world that changes (issue 26): ground truth (measurement only), the users' reports as the UAV
# receives them (what the planner and beamformer see), and the active sensing tasks (planner-owned).
WORLD_USERS = 'isac/world/users'
USER_REPORTS = 'isac/users'
SENSING_TASKS = 'isac/sensing/tasks'

# Channels of the live view's Foxglove WebSocket server (isac_live; not ROS topics): besides every
# topic above with its ROS 2 schema, the scene and paths (foxglove.SceneUpdate), the vehicle pose
# (foxglove.FrameTransform) and plottable JSON channels.
LIVE_SCENE = 'isac/live/scene'
LIVE_PATHS = 'isac/live/paths'
LIVE_TF = 'isac/live/tf'
LIVE_PLANNER_PROGRESS = 'isac/live/planner_progress'
LIVE_SENSING_MARGIN = 'isac/live/sensing_margin'
LIVE_STATUS = 'isac/live/status'

SOLVE_BEAMFORMING = 'isac_beamformer/solve'
SOLVE_BEAMFORMING_TYPE = 'isac_msgs/srv/SolveBeamforming'
ADD_SENSING_TASK = 'isac/sensing/add_task'
ADD_SENSING_TASK_TYPE = 'isac_msgs/srv/AddSensingTask'
REMOVE_SENSING_TASK = 'isac/sensing/remove_task'
REMOVE_SENSING_TASK_TYPE = 'isac_msgs/srv/RemoveSensingTask'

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
    Topic(WORLD_USERS, 'isac_msgs/msg/UserPositions', RELIABLE),
    Topic(USER_REPORTS, 'isac_msgs/msg/UserReports', RELIABLE),
    Topic(SENSING_TASKS, 'isac_msgs/msg/SensingTasks', LATCHED),
)
BY_NAME: dict[str, Topic] = {t.name: t for t in MISSION_TOPICS}
# The visualizer's scene (isac_bringup; latched with a deeper writer history, isac_common.qos.SCENE_QOS).
MARKERS_TOPIC = Topic(MARKERS, 'visualization_msgs/msg/MarkerArray', LATCHED)
# Every topic the product publishes (what the live view serves with its ROS 2 schema).
PRODUCT_TOPICS: tuple[Topic, ...] = MISSION_TOPICS + (MARKERS_TOPIC,)


def register(topic: Topic) -> None:
    """Add a topic to the contract table (used by packages that own an optional topic)."""
    BY_NAME[topic.name] = topic


# First tokens of the table's names: a namespace may not start with one of them.
_TABLE_ROOTS = frozenset(t.name.split('/')[0] for t in PRODUCT_TOPICS if not t.name.startswith('/'))


def namespace_error(namespace: str) -> str:
    """Why ``namespace`` is not a ROS namespace (``uav1``, ``/uav1``, ``/fleet/uav1`` or ``/``
    are), or '' when it is."""
    if not isinstance(namespace, str) or not namespace:
        return "a namespace must not be empty (the root namespace is '/')"
    if namespace == ROOT:
        return ''
    if len(namespace) > MAX_NAMESPACE_LENGTH:
        return f'{len(namespace)} characters; at most {MAX_NAMESPACE_LENGTH}'
    body = namespace[1:] if namespace.startswith('/') else namespace
    for token in body.split('/'):
        if not _TOKEN.fullmatch(token):
            why = 'an empty token (// or a trailing /)' if not token else f'the token {token!r}'
            return (f"{why}: tokens are letters, digits and '_', not starting with a digit")
    first = body.split('/')[0]
    if first in _TABLE_ROOTS:
        # /uav/isac/scenario would be a root graph's /uav/... topic to its recorder
        return f"its first token {first!r} begins the table's own names ({', '.join(sorted(_TABLE_ROOTS))})"
    return ''


def normalize_namespace(namespace: str) -> str:
    """The absolute form of a valid namespace (``uav1`` -> ``/uav1``; ``/`` stays); ValueError
    with one line naming the defect otherwise."""
    why = namespace_error(namespace)
    if why:
        raise ValueError(f'{namespace!r} is not a ROS namespace: {why}')
    return namespace if namespace.startswith('/') else '/' + namespace


def qualified(name: str, namespace: str = ROOT) -> str:
    """The fully qualified name of the table's ``name`` in ``namespace`` (rcl's expansion of a
    relative name: ``qualified('isac/scenario', '/uav1') == '/uav1/isac/scenario'``); an absolute
    name stays as it is."""
    if name.startswith('/'):
        return name
    ns = normalize_namespace(namespace)
    return ('' if ns == ROOT else ns) + '/' + name


def relative(name: str, namespace: str = ROOT) -> str | None:
    """The table name that ``name`` (fully qualified) is in ``namespace``: the inverse of
    :func:`qualified` for names under the namespace; None for a name outside it."""
    ns = normalize_namespace(namespace)
    prefix = '/' if ns == ROOT else ns + '/'
    return name[len(prefix):] if name.startswith(prefix) and len(name) > len(prefix) else None
