"""Messages of the mission graph -> the live view's Foxglove channels.  No rclpy: the inputs are
ROS 2 messages by attribute (rclpy's classes or rosbags' decoded dataclasses alike), the outputs
foxglove-sdk messages or JSON dicts.

- :func:`ros2_schema`: a product topic's ``ros2msg`` schema (the full definition text a bag embeds),
  so that its raw CDR bytes are served as the graph carries them;
- :class:`LiveView`: the state of the scene (scenario, latest odometry, rates, gains, planned and
  flown paths) and what each input message turns into: a ``foxglove.FrameTransform`` per odometry
  sample, a ``foxglove.SceneUpdate`` of users / targets / beams / the UAV and one of the paths every
  ``scene_period_s`` of sim time, JSON samples of the planner's progress and of the sensing margin.

Stamps: every derived message carries the sim time of the sample it was made from (header stamps
of the graph are sim time, plan time 0 = sim time 1.0 s, :mod:`isac_common.simtime`).  Planner
status arrives before the plant's clock starts: its progress samples are stamped with the latest
``/clock`` seen, and before the first one with the clock's start (sim time 1.0 s, plan time 0), so
that planning progress sits at the left edge of the flight's time axis.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any, Callable, Iterable, Optional

import numpy as np
from foxglove import Schema
from foxglove.messages import (Color, CubePrimitive, FrameTransform, LinePrimitive, LinePrimitiveLineType,
                               Point3, Pose, Quaternion, SceneEntity, SceneUpdate, SpherePrimitive,
                               TextPrimitive, Timestamp, Vector3)

from isac_analysis import beam_map as bm
from isac_bringup import markers as mk
from isac_common import topics
from isac_common.msgdefs import definition_text
from isac_common.simtime import SIM_TIME_OFFSET_S, plan_time

FRAME = mk.FRAME                    # 'map' (ENU, metres), as the graph's headers
UAV_FRAME = 'base_link'             # odometry's child frame (uav_dynamics_sim.conversions)
PLAN_COLOUR = (0.2, 0.5, 1.0, 1.0)
FLOWN_COLOUR = (1.0, 0.55, 0.0, 1.0)

# JSON schemas of the plottable channels (a Foxglove Plot reads ``header.stamp`` as the time).
_STAMP = {'type': 'object', 'properties': {'sec': {'type': 'integer'}, 'nsec': {'type': 'integer'}}}
_HEADER = {'type': 'object', 'properties': {'stamp': _STAMP, 'frame_id': {'type': 'string'}}}
PLANNER_PROGRESS_SCHEMA = {
    'title': 'isac.PlannerProgress', 'type': 'object',
    'properties': {'header': _HEADER, 'scheme': {'type': 'string'}, 'phase': {'type': 'string'},
                   'outer_iteration': {'type': 'integer'}, 'inner_iteration': {'type': 'integer'},
                   'avg_rate': {'type': 'number'}, 'penalty': {'type': 'number'},
                   'max_constraint_violation': {'type': 'number'}, 'elapsed_s': {'type': 'number'},
                   'converged': {'type': 'boolean'}, 'revision': {'type': 'integer'}}}
SENSING_MARGIN_SCHEMA = {
    'title': 'isac.SensingMargin', 'type': 'object',
    'properties': {'header': _HEADER, 't_plan': {'type': 'number'}, 'slot': {'type': 'integer'},
                   'min_margin_db': {'type': 'number'}, 'violated': {'type': 'boolean'},
                   'margins_db': {'type': 'array', 'items': {'type': 'number'}}}}
STATUS_SCHEMA = {
    'title': 'isac.LiveStatus', 'type': 'object',
    'properties': {**{k: {'type': 'integer'} for k in (
        'received', 'served', 'outbox_dropped', 'client_overflows', 'bad_messages', 'clients')},
        'served_by_channel': {'type': 'object', 'additionalProperties': {'type': 'integer'}}}}


def json_schema(schema: dict) -> Schema:
    """A named ``jsonschema`` Schema for a JSON channel."""
    return Schema(name=schema['title'], encoding='jsonschema', data=json.dumps(schema).encode())


def ros2_schema(msgtype: str) -> Schema:
    """The ``ros2msg`` schema of ``pkg/msg/Type``: the type's definition followed by its
    dependencies, as rosbag2 embeds it (KeyError if the type is not installed)."""
    return Schema(name=msgtype, encoding='ros2msg', data=definition_text(msgtype).encode())


# --------------------------------------------------------------------------- small pieces
def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a builtin_interfaces/Time."""
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def timestamp(ns: int) -> Timestamp:
    return Timestamp(sec=int(ns // 10**9), nsec=int(ns % 10**9))


def json_header(ns: int, frame_id: str = '') -> dict:
    return {'stamp': {'sec': int(ns // 10**9), 'nsec': int(ns % 10**9)}, 'frame_id': frame_id}


def _colour(c: Iterable[float]) -> Color:
    r, g, b, a = (float(v) for v in c)
    return Color(r=r, g=g, b=b, a=a)


def _pose(xyz: Iterable[float], q_xyzw: Iterable[float] = (0.0, 0.0, 0.0, 1.0)) -> Pose:
    x, y, z = (float(v) for v in xyz)
    qx, qy, qz, qw = (float(v) for v in q_xyzw)
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))


def _points(xyz: np.ndarray) -> list[Point3]:
    return [Point3(x=float(x), y=float(y), z=float(z)) for x, y, z in np.asarray(xyz, float).reshape(-1, 3)]


def _xyz(p: Any) -> np.ndarray:
    return np.array([p.x, p.y, p.z], float)


def frame_transform(odom: Any) -> FrameTransform:
    """``map`` -> ``base_link`` at the odometry pose, stamped with its sim time."""
    p, o = odom.pose.pose.position, odom.pose.pose.orientation
    return FrameTransform(timestamp=timestamp(stamp_ns(odom.header.stamp)),
                          parent_frame_id=odom.header.frame_id or FRAME,
                          child_frame_id=odom.child_frame_id or UAV_FRAME,
                          translation=Vector3(x=float(p.x), y=float(p.y), z=float(p.z)),
                          rotation=Quaternion(x=float(o.x), y=float(o.y), z=float(o.z), w=float(o.w)))


def planner_progress(status: Any, ns: int) -> dict:
    """One plottable sample of the planner's progress, stamped ``ns`` (see the module doc)."""
    return {'header': json_header(ns), 'scheme': str(status.scheme), 'phase': str(status.phase),
            'outer_iteration': int(status.outer_iteration), 'inner_iteration': int(status.inner_iteration),
            'avg_rate': float(status.avg_rate), 'penalty': float(status.penalty),
            'max_constraint_violation': float(status.max_constraint_violation),
            'elapsed_s': float(status.elapsed_s), 'converged': bool(status.converged),
            'revision': int(status.revision)}


def margins_db(gains_w: Iterable[float], thresholds_w: Iterable[float]) -> list[float]:
    """10 log10(Theta_r,j / Theta_j^th) per target [dB]."""
    g = np.maximum(np.asarray(gains_w, float), 1e-300)
    th = np.maximum(np.asarray(thresholds_w, float), 1e-300)
    return [float(v) for v in 10.0 * np.log10(g / th)]


def sensing_margin(gain: Any) -> dict:
    """One plottable sample of the sensing margin (a BeamPatternGain), on its sim-time stamp."""
    ns = stamp_ns(gain.header.stamp)
    return {'header': json_header(ns, FRAME), 't_plan': plan_time(gain.header.stamp), 'slot': int(gain.slot),
            'min_margin_db': float(gain.min_margin_db), 'violated': bool(gain.violated),
            'margins_db': margins_db(gain.gains_w, gain.thresholds_w)}


# --------------------------------------------------------------------------- the scene
@dataclass
class ScenePlace:
    """The fixed part of the scene, from /isac/scenario."""

    users: np.ndarray          # (M, 3)
    targets: np.ndarray        # (J, 3)
    thresholds_w: np.ndarray   # (J,)
    start: np.ndarray          # (3,) at flying height
    goal: np.ndarray

    @staticmethod
    def from_msg(scn: Any) -> 'ScenePlace':
        z = float(scn.altitude)
        start, goal = _xyz(scn.start), _xyz(scn.goal)
        start[2] = goal[2] = z
        return ScenePlace(users=np.array([_xyz(p) for p in scn.users], float).reshape(-1, 3),
                          targets=np.array([_xyz(p) for p in scn.targets], float).reshape(-1, 3),
                          thresholds_w=np.asarray(scn.gain_thresholds_w, float), start=start, goal=goal)


@dataclass
class LiveView:
    """What the live view shows; :meth:`on_message` returns the derived messages of one input as
    ``(channel topic, message)`` pairs (Foxglove messages or JSON dicts)."""

    scene_period_s: float = 0.1            # sim s between scene / path updates in flight
    max_path_points: int = mk.MAX_PATH_POINTS
    place: Optional[ScenePlace] = None
    plan_xyz: Optional[np.ndarray] = None
    flown: list = field(default_factory=list)          # [(x, y, z)] every scene_period_s
    uav_xyz: Optional[np.ndarray] = None
    uav_q: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))
    rates: Optional[np.ndarray] = None
    gains: Optional[np.ndarray] = None
    clock_ns: Optional[int] = None                     # latest /clock
    last_scene_ns: Optional[int] = None
    latest: dict = field(default_factory=dict)         # derived channel -> its last message (replay)

    def __post_init__(self) -> None:
        self._handlers: dict[str, Callable[[Any], list]] = {
            topics.SCENARIO: self._scenario, topics.PLAN_PATH: self._plan, topics.ODOMETRY: self._odometry,
            topics.COMM_RATES: self._rates, topics.BEAM_PATTERN_GAIN: self._gain,
            topics.PLANNER_STATUS: self._status, topics.CLOCK: self._clock}

    def inputs(self) -> tuple[str, ...]:
        """The topics whose decoded messages :meth:`on_message` takes."""
        return tuple(self._handlers)

    def on_message(self, topic: str, msg: Any) -> list[tuple[str, Any]]:
        out = self._handlers[topic](msg)
        for channel, m in out:
            self.latest[channel] = m
        return out

    # -- inputs ------------------------------------------------------------------------------
    def _scenario(self, scn: Any) -> list:
        self.place = ScenePlace.from_msg(scn)
        return [(topics.LIVE_SCENE, self.scene(self.progress_stamp_ns()))]

    def _plan(self, path: Any) -> list:
        pts = np.array([_xyz(q.pose.position) for q in path.poses], float).reshape(-1, 3)
        if len(pts) < 2 or not np.all(np.isfinite(pts)):
            raise ValueError(f'a plan path of {len(pts)} poses (need >= 2 finite)')
        self.plan_xyz = pts
        return [(topics.LIVE_PATHS, self.paths(stamp_ns(path.header.stamp)))]

    def _odometry(self, odom: Any) -> list:
        p, o = odom.pose.pose.position, odom.pose.pose.orientation
        xyz, q = np.array([p.x, p.y, p.z], float), np.array([o.x, o.y, o.z, o.w], float)
        if not (np.all(np.isfinite(xyz)) and np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3):
            raise ValueError('odometry with a non-finite position or a non-unit orientation')
        self.uav_xyz, self.uav_q = xyz, q
        ns = stamp_ns(odom.header.stamp)
        out: list = [(topics.LIVE_TF, frame_transform(odom))]
        if self.last_scene_ns is None or ns - self.last_scene_ns >= self.scene_period_s * 1e9 - 1:
            self.last_scene_ns = ns
            self.flown.append(xyz)
            out.append((topics.LIVE_PATHS, self.paths(ns)))
            if self.place is not None:
                out.append((topics.LIVE_SCENE, self.scene(ns)))
        return out

    def _rates(self, m: Any) -> list:
        self.rates = np.asarray(m.user_rates, float)
        return []

    def _gain(self, m: Any) -> list:
        self.gains = np.asarray(m.gains_w, float)
        return [(topics.LIVE_SENSING_MARGIN, sensing_margin(m))]

    def _status(self, m: Any) -> list:
        return [(topics.LIVE_PLANNER_PROGRESS, planner_progress(m, self.progress_stamp_ns()))]

    def _clock(self, m: Any) -> list:
        self.clock_ns = stamp_ns(m.clock)
        return []

    def progress_stamp_ns(self) -> int:
        """The latest /clock, or before the clock starts its start (sim 1.0 s = plan time 0)."""
        return self.clock_ns if self.clock_ns is not None else int(SIM_TIME_OFFSET_S * 1e9)

    # -- outputs -----------------------------------------------------------------------------
    def scene(self, ns: int) -> SceneUpdate:
        """Users (coloured by rate), targets (green at or above their threshold, red below), the
        beams as lines from the UAV to every user and target in the same colours, start and goal,
        and the UAV; one complete update (entities replace those of the same id)."""
        place, ts = self.place, timestamp(ns)
        grey = mk.MarkerStyle().grey
        m, j = len(place.users), len(place.targets)
        rates = self.rates if self.rates is not None and len(self.rates) == m else None
        gains = self.gains if self.gains is not None and len(self.gains) == j == len(place.thresholds_w) else None
        ucol = bm.rate_colours(rates) if rates is not None else np.tile(grey, (m, 1))
        tcol = bm.margin_colours(gains, place.thresholds_w) if gains is not None else np.tile(grey, (j, 1))

        def entity(eid: str, **prims: Any) -> SceneEntity:
            return SceneEntity(timestamp=ts, frame_id=FRAME, id=eid, **prims)

        labels = [TextPrimitive(pose=_pose(p + [0.0, 0.0, mk.LABEL_HEIGHT_M + 4.0]), billboard=True, font_size=14.0,
                                scale_invariant=True, color=_colour((1.0, 1.0, 1.0, 1.0)),
                                text=f'u{i}' + (f' {rates[i]:.2f}' if rates is not None else ''))
                  for i, p in enumerate(place.users)]
        entities = [
            entity('users', spheres=[SpherePrimitive(pose=_pose(p), size=Vector3(x=9.0, y=9.0, z=9.0),
                                                     color=_colour(c)) for p, c in zip(place.users, ucol)],
                   texts=labels),
            entity('targets', cubes=[CubePrimitive(pose=_pose(p), size=Vector3(x=5.0, y=5.0, z=5.0),
                                                   color=_colour(c)) for p, c in zip(place.targets, tcol)]),
            entity('start_goal', spheres=[SpherePrimitive(pose=_pose(p), size=Vector3(x=8.0, y=8.0, z=8.0),
                                                          color=_colour(FLOWN_COLOUR))
                                          for p in (place.start, place.goal)]),
        ]
        if self.uav_xyz is not None:
            ends = np.vstack([place.users, place.targets])
            seg = np.empty((2 * len(ends), 3))
            seg[0::2], seg[1::2] = self.uav_xyz, ends
            cols = np.repeat(np.vstack([ucol, tcol]), 2, axis=0)
            entities.append(entity('beams', lines=[LinePrimitive(
                type=LinePrimitiveLineType.LineList, thickness=2.0, scale_invariant=True, points=_points(seg),
                colors=[_colour(c) for c in cols])]))
            sx, sy, sz = mk.UAV_SIZE_M
            entities.append(entity('uav', cubes=[CubePrimitive(pose=_pose(self.uav_xyz, self.uav_q),
                                                               size=Vector3(x=sx, y=sy, z=sz),
                                                               color=_colour((0.9, 0.9, 0.95, 1.0)))]))
        return SceneUpdate(entities=entities)

    def paths(self, ns: int) -> SceneUpdate:
        """The planned path (``plan``) and the flown one (``flown``, a point every
        ``scene_period_s``), each decimated to ``max_path_points``."""
        ts, entities = timestamp(ns), []
        for eid, pts, col in (('plan', self.plan_xyz, PLAN_COLOUR),
                              ('flown', np.asarray(self.flown, float).reshape(-1, 3) if self.flown else None,
                               FLOWN_COLOUR)):
            if pts is not None and len(pts) >= 2:
                entities.append(SceneEntity(timestamp=ts, frame_id=FRAME, id=eid, lines=[LinePrimitive(
                    type=LinePrimitiveLineType.LineStrip, thickness=3.0, scale_invariant=True,
                    points=_points(mk.decimate(pts, self.max_path_points)), color=_colour(col))]))
        return SceneUpdate(entities=entities)
