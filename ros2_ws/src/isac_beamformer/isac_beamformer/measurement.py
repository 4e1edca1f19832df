"""What the sensing monitor measures, without rclpy: at one odometry sample, with the beams in force
of its slot, the received beam-pattern gain (12) at every target and the user rates (11).

The rates are computed at the users' TRUE positions once the ground truth ``isac/world/users``
arrives (issue 26; each user's last true sample moved on with its velocity to the odometry time,
isac_common.slot_world.truth_at; an absent user has rate 0), at the scenario's users before (and in
graphs without a world node: the paper).  The planner and the beamformer never read that topic.

Sensing tasks (issue 26): the latched ``isac/sensing/tasks`` adds, at every sample, the gain (12) at
the points of every task other than task 0 of the set in force at the sample's time (the newest
stamped at or before it: a change may overtake samples waiting for their beams) whose effective
window contains that time (BeamPatternGain.task_ids / task_gains_w / task_thresholds_w; gains_w
stays the scenario's targets)."""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from isac_beamformer import channel
from isac_beamformer.conversions import point
from isac_common.scenario import Scenario
from isac_common.simtime import plan_time
from isac_common.slot_world import truth_at
from isac_common.units import ratio_db
from isac_common.validation import odometry_position


class Measurement:
    """The ground truth of the users and the task sets heard so far, and the measurement of a sample."""

    def __init__(self, scn: Scenario) -> None:
        self.scn = scn
        # the ground truth of the users (None until the world node speaks): per user its last
        # sample's sim time, presence, position and velocity
        self.truth: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        # (plan time of the set's stamp, its added tasks): a sample is measured against the set in force at
        # its own time, not the newest (samples wait for their beams; a change can overtake them)
        self.task_sets: list[tuple[float, list]] = []

    def take_truth(self, got: tuple) -> bool:
        """One validated UserPositions (isac_common.validation.user_positions: sim time, ids, presence,
        positions, velocities); True for the first (the rates follow the truth from then on)."""
        t, ids, present, xy, v = got
        first = self.truth is None
        if first:
            M = self.scn.num_users
            self.truth = (np.full(M, t), np.ones(M, bool), np.array(self.scn.users, float), np.zeros((M, 2)))
        st, pr, pos, vel = self.truth
        newer = t >= st[ids]          # a late sample does not replace a newer one
        ids = ids[newer]
        st[ids], pr[ids], pos[ids], vel[ids] = t, present[newer], xy[newer], v[newer]
        return first

    def take_tasks(self, t_stamp: float, tasks: list) -> None:
        """A task set stamped at plan time ``t_stamp``."""
        self.task_sets.append((t_stamp, [t for t in tasks if t.task_id != 0]))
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

    def measure(self, msg: Any, slot: int, w: np.ndarray, gd: np.ndarray) -> tuple[Any, Any]:
        """(BeamPatternGain, CommRates) of the odometry sample ``msg`` in ``slot`` with beams (w, G_d)."""
        from isac_msgs.msg import BeamPatternGain, CommRates
        scn = self.scn
        pos = np.array([odometry_position(msg)])   # the node validated it (isac_common.validation)
        gains = channel.beam_pattern_gains(pos, w[None], gd[None], scn)[0]
        if self.truth is None:
            rates = channel.user_rates(pos, w[None], gd[None], scn)[0]
        else:
            st, pr, xy, v = self.truth
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
            users, present = truth_at(np.array([t]), st[None], pr[None], xy[None], v[None])
            rates = channel.user_rates_at(pos, w[None], gd[None], scn, users, present)[0]
        th = scn.gain_thresholds_w
        with np.errstate(divide='ignore'):
            margins = ratio_db(gains, th)
        where = point(pos[0, 0], pos[0, 1], scn.altitude)
        g = BeamPatternGain(header=msg.header, uav_position=where, gains_w=gains.tolist(),
                            thresholds_w=th.tolist(), min_margin_db=float(np.min(margins)),
                            violated=bool(np.any(gains < th)), slot=slot)
        g.header.frame_id = 'map'
        pts, tth, ids = self.task_points(plan_time(msg.header.stamp))
        if len(pts):
            # (12) reads only the points from the scenario: an unvalidated copy (finite points: conversions)
            tg = channel.beam_pattern_gains(pos, w[None], gd[None], dataclasses.replace(scn, targets=pts))[0]
            g.task_ids, g.task_gains_w, g.task_thresholds_w = [int(i) for i in ids], tg.tolist(), tth.tolist()
        r = CommRates(header=g.header, uav_position=where, user_rates=rates.tolist(),
                      weighted_sum_rate=float(np.dot(scn.user_weights, rates)), slot=slot)
        return g, r
