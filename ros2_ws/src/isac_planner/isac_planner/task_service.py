"""The planner's answers to ``isac/sensing/add_task`` / ``remove_task`` (issue 26), without rclpy:
the book of tasks (:class:`isac_planner.task_check.TaskBook`: task 0 is the scenario's area), the
positions of the plan in force and the newest odometry fix the check reads.  A request is answered
in the call (bounded by the book's budget of solver time, holding neither the plan nor the plant),
never by a crash; every decision is a PlannerStatus of phase ``sensing_task`` and a log line, every
change republishes the latched ``isac/sensing/tasks`` (through isac_planner.planner_outputs)."""
from __future__ import annotations

import time
import traceback
from typing import Any, Optional

import numpy as np

from isac_common.limits import Limits
from isac_common.scenario import Scenario
from isac_common.simtime import plan_time
from isac_planner.task_check import TaskBook


class TaskService:
    """``out``: the node's PlannerOutputs (its ``sim_stamp`` is the time of a request), ``log`` its logger."""

    def __init__(self, scenario: Scenario, limits: Limits, budget_s: float, out: Any, log: Any) -> None:
        self.scenario, self.limits, self.out, self.log = scenario, limits, out, log
        self.book = TaskBook(scenario, limits, budget_s)
        self.plan_path: Optional[tuple] = None          # (t, positions) of the plan in force (plan_published)
        self.last_fix = (0.0, np.asarray(scenario.start, float))   # (plan time, xy) of the newest odometry

    def fix(self, t_plan: float, x: float, y: float) -> None:
        """The newest odometry fix (one reference assignment: the task callbacks read it as it is)."""
        self.last_fix = (t_plan, np.array([x, y]))

    def plan_published(self, res: Any) -> None:
        """The plan in force's positions after publishing ``res``: a revision replaces its remainder."""
        t, p = np.asarray(res.trajectory.t, float), np.asarray(res.trajectory.position, float)[:, :2]
        old = self.plan_path
        if int(getattr(res, 'revision', 0)) > 0 and old is not None:
            keep = old[0] < t[0] - 1e-9
            t, p = np.concatenate([old[0][keep], t]), np.concatenate([old[1][keep], p])
        self.plan_path = (t, p)

    def now(self) -> float:
        """Plan time of the latest ``/clock`` (0 before the flight)."""
        return max(plan_time(self.out.sim_stamp), 0.0)

    def publish(self) -> None:
        self.out.tasks(self.book.tasks())

    def on_add(self, req: Any, resp: Any) -> Any:
        """The AddSensingTask service: answer, status, log line (and the new latched set)."""
        t0 = time.monotonic()
        if self.add(req, resp, self.now()):
            self.publish()
        latency, ok = time.monotonic() - t0, resp.accepted
        self.out.task_decision(int(req.task_id), 'accepted' if ok else 'refused', resp.first_slot, latency, resp.reason)
        line = f'sensing task {int(req.task_id)} {"accepted" if ok else "refused"} in {latency:.3f} s: {resp.reason}'
        if ok:   # two call sites: rclpy fixes a call site's severity on its first call
            self.log.info(line)
        else:
            self.log.warning(line)
        return resp

    def on_remove(self, req: Any, resp: Any) -> Any:
        """The RemoveSensingTask service: answer, status, log line (and the new latched set)."""
        ok = self.remove(req, resp, self.now())
        if ok:
            self.publish()
        self.out.task_decision(int(req.task_id), 'removed' if ok else 'not_removed', resp.first_slot, 0.0, resp.reason)
        self.log.info(f'sensing task {int(req.task_id)}: {resp.reason}')
        return resp

    def add(self, req: Any, resp: Any, now: float) -> bool:
        """Answer an AddSensingTask request at plan time ``now`` into ``resp``; True if a task was
        added (the latched set changed)."""
        try:
            t_fix, xy = self.last_fix
            pos_now = xy if t_fix >= now - self.scenario.slot_duration_s else np.asarray(self.scenario.start, float)
            pts = req.points
            if len(pts) > self.limits.max_targets:       # before converting a huge list
                ok, why, task, first = (False, f'{len(pts)} points, over the limit max_targets = '
                                        f'{self.limits.max_targets}', None, 0)
            else:
                ok, why, task, first = self.book.add(
                    int(req.task_id), (req.center.x, req.center.y), float(req.size_x_m), float(req.size_y_m),
                    float(req.grid_spacing_m), [(p.x, p.y) for p in pts], float(req.gain_threshold_dbm),
                    float(req.start_s), float(req.end_s), now_s=now, position_now=pos_now, plan_path=self.plan_path)
        except Exception as exc:  # noqa: BLE001 - a bad request is answered, never a crash
            self.log.debug(traceback.format_exc())
            ok, why, task, first = False, f'request not understood: {type(exc).__name__}: {exc}', None, 0
        resp.accepted, resp.reason, resp.first_slot = ok, why.replace('\n', ' '), int(first)
        if task is not None:
            from isac_beamformer.conversions import sensing_task_to_msg
            resp.task = sensing_task_to_msg(task)
        return task is not None

    def remove(self, req: Any, resp: Any, now: float) -> bool:
        """Answer a RemoveSensingTask request at plan time ``now`` into ``resp``; True if removed."""
        ok, why, first = self.book.remove(int(req.task_id), now)
        resp.removed, resp.reason, resp.first_slot = ok, why, int(first)
        return ok
