"""The visualizer's inputs, without rclpy: what it holds of the mission topics to draw a scene of one
BeamPatternGain sample (the plan path, the beams of each slot, the odometry attitude, the user rates
and the users' ground truth of the same stamp), and when a sample is drawn (:meth:`SceneInputs.due`:
a new slot, ``period_s`` of sim time since the last scene, or a new plan in flight)."""
from __future__ import annotations

import collections
import math
from typing import Any

import numpy as np

from isac_beamformer.conversions import beams_from_msg
from isac_common.scenario import Scenario
from isac_common.simtime import plan_time

from . import markers as mk

KEEP = 400   # odometry / rates samples kept to pair with a gain sample of the same stamp


def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 10**9 + int(stamp.nanosec)


def _keep(store: collections.OrderedDict, key: int, value: Any) -> None:
    store[key] = value
    while len(store) > KEEP:
        store.popitem(last=False)


def _match(store: collections.OrderedDict, key: int) -> Any:
    """The sample of stamp ``key``; before it arrived, the latest received (a scene's text and colours
    then depend on the topics' arrival order)."""
    if key in store:
        return store[key]
    return next(reversed(store.values())) if store else None


class SceneInputs:
    def __init__(self, scn: Scenario, period_s: float) -> None:
        self.scn, self.period = scn, period_s
        self.path: np.ndarray | None = None
        self.beams: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self.odom: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
        self.rates: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
        # the ground truth (measurement, as the monitor's): stamp -> (positions (M, 2), present (M,)),
        # each user carried forward from its last sample
        self.truth: collections.OrderedDict[int, tuple[np.ndarray, np.ndarray]] = collections.OrderedDict()
        self.truth_now = (np.asarray(scn.users, float)[:, :2].copy(), np.ones(scn.num_users, bool))
        self.last_slot: int | None = None
        self.last_t = -math.inf
        self.plan_dirty = False
        self.pending: Any = None          # a gain sample waiting for its slot's beams
        self.flying = False

    # -- inputs (each returns '' or why the message is ignored) ------------------------------------
    def take_path(self, msg: Any) -> str:
        pts = np.array([[q.pose.position.x, q.pose.position.y, q.pose.position.z] for q in msg.poses], float)
        if len(pts) < 2 or not np.all(np.isfinite(pts)):
            return f'ignoring a plan path of {len(pts)} poses (need >= 2 finite)'
        self.path = pts.reshape(-1, 3)
        if self.flying:
            self.plan_dirty = True   # shown with the next gain sample
        return ''

    def take_odometry(self, msg: Any) -> None:
        o = msg.pose.pose.orientation
        q = np.array([o.x, o.y, o.z, o.w], float)
        if np.all(np.isfinite(q)) and abs(np.linalg.norm(q) - 1.0) < 1e-3:
            _keep(self.odom, stamp_ns(msg.header.stamp), q)

    def take_rates(self, msg: Any) -> None:
        _keep(self.rates, stamp_ns(msg.header.stamp), np.asarray(msg.user_rates, float))

    def take_truth(self, msg: Any) -> str:
        ids, xy = list(msg.user_ids), np.array([[p.x, p.y] for p in msg.positions], float).reshape(-1, 2)
        M = self.scn.num_users
        if not (len(ids) == len(msg.present) == len(xy)) or any(not 0 <= i < M for i in ids) \
                or len(set(ids)) != len(ids) or not np.all(np.isfinite(xy)):
            return f'ignoring ground truth that does not fit the scenario\'s {M} users'
        pos, present = (a.copy() for a in self.truth_now)
        pos[ids], present[ids] = xy, np.asarray(msg.present, bool)
        self.truth_now = (pos, present)
        _keep(self.truth, stamp_ns(msg.header.stamp), self.truth_now)
        return ''

    def take_beams(self, msg: Any) -> str:
        try:
            w, gd = beams_from_msg(msg)
            if w.shape != (self.scn.num_users, self.scn.num_antennas):
                raise ValueError(f'beams for M={w.shape[0]}, N={w.shape[1]}')
        except ValueError as exc:
            return f'ignoring malformed beams for slot {msg.slot}: {exc}'
        self.beams[int(msg.slot)] = (w, gd)
        return ''

    def truth_at(self, stamp: int) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """The newest truth sample at or before ``stamp`` (else the oldest held); None without any."""
        if not self.truth:
            return None, None
        before = [k for k in self.truth if k <= stamp]
        return self.truth[max(before)] if before else next(iter(self.truth.values()))

    # -- scenes ----------------------------------------------------------------------------------
    def due(self, msg: Any) -> bool:
        """Whether the gain sample ``msg`` (finite position) is to be drawn now; one whose slot has
        no beams yet is held (:attr:`pending`, drawn when they arrive: topics are not ordered)."""
        self.flying = True
        slot, t = int(msg.slot), plan_time(msg.header.stamp)
        if not (slot != self.last_slot or t >= self.last_t + self.period - 1e-9 or self.plan_dirty):
            return False
        if slot not in self.beams:
            self.pending = msg
            return False
        return True

    def take_pending(self) -> Any:
        """The held gain sample, if its slot's beams are in now (then no longer held)."""
        if self.pending is not None and int(self.pending.slot) in self.beams:
            pending, self.pending = self.pending, None
            return pending
        return None

    def scene(self, g: Any) -> mk.SceneState:
        """The scene of the gain sample ``g``."""
        stamp, slot = stamp_ns(g.header.stamp), int(g.slot)
        state = mk.SceneState(
            stamp_ns=stamp, path_xyz=self.path,
            uav_xyz=np.array([g.uav_position.x, g.uav_position.y, g.uav_position.z], float),
            uav_quat_xyzw=_match(self.odom, stamp), t_plan=plan_time(g.header.stamp), slot=slot,
            target_gains_w=np.asarray(g.gains_w, float), thresholds_w=np.asarray(g.thresholds_w, float),
            user_rates=_match(self.rates, stamp), beams=self.beams.get(slot))
        state.users_xy, state.users_present = self.truth_at(stamp)
        return state

    def shown(self, g: Any) -> None:
        """The scene of ``g`` was published."""
        self.last_slot, self.last_t, self.plan_dirty = int(g.slot), plan_time(g.header.stamp), False
