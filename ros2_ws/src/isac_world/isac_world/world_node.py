"""The world node: the ground truth of the ground users on sim time and their reports (issue 26).

Thin wiring around :mod:`isac_common.world` (the tracks of scenario x profile x seed) and
:mod:`isac_common.reports` (period, latency, noise, dropout). Driven by ``/clock`` (the plant's sim
time): at every truth tick ``j / truth_rate_hz`` the clock has reached it publishes
``isac/world/users`` (UserPositions: true positions, velocities, presence at the tick), at every
receipt tick ``k report_period_s`` ``isac/users`` (UserReports, the reports received then). Ticks are
on a fixed grid from plan time 0 and published in order, each exactly once, whatever the clock's
sample rate: the bag's world does not depend on the machine's load. Nothing is published before
the flight's clock runs.

The world's events include sensing tasks that arrive in flight: with ``tasks_file`` (``isac mission
--tasks``, :mod:`isac_common.task_requests`) the node sends each request to the planner's
``isac/sensing/add_task`` once the clock reaches its ``at_s``, one at a time in the file's order
(asynchronously: the executor is never blocked), and logs the answer. A service not available by
``at_s + task_service_timeout_s`` (or silent that long after the call) is logged once and the
request dropped; the node carries on.
"""
from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Vector3
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from isac_common import topics
from isac_common.errors import InputError
from isac_common.limits import declare_limits
from isac_common.node_runtime import run_node
from isac_common.qos import qos_for
from isac_common.reports import Reporter, model_from_params
from isac_common.scenario import load_scenario
from isac_common.simtime import plan_time, stamp_ns
from isac_common.task_requests import TaskRequest, load_task_requests
from isac_common.world import DEFAULT_WORLD, build_world
from isac_msgs.msg import UserPositions, UserReport, UserReports
from isac_msgs.srv import AddSensingTask

MAX_TICKS_PER_CLOCK = 10_000   # a clock jump publishes at most this many ticks of each kind at once


def _ro(text: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, read_only=True)


def _stamp(t_plan: float) -> Time:
    ns = stamp_ns(t_plan)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class WorldNode(Node):
    def __init__(self) -> None:
        super().__init__('isac_world')
        d = self.declare_parameter
        d('scenario', 'paper', _ro('scenario name or YAML (users, horizon, optional user_tracks)'))
        d('world', 'static', _ro('world profile (isac_common/config/worlds.yaml): static, walk, drive, churn'))
        d('seed', 0, _ro("mission seed (the world's own streams world.tracks / world.reports)"))
        d('report_period_s', 0.5, _ro('time between user reports [s] (2 Hz)'))
        d('report_latency_s', 0.3, _ro('report receipt minus measurement time [s]'))
        d('report_noise_m', 2.0, _ro('report position noise std per axis [m]'))
        d('report_dropout', 0.0, _ro("probability that one user's report of a tick is lost"))
        d('truth_rate_hz', 10.0, _ro('rate of the ground truth on isac/world/users [Hz]'))
        d('tasks_file', '', _ro('YAML of sensing tasks sent to isac/sensing/add_task at their at_s (empty: none)'))
        d('task_service_timeout_s', 10.0, _ro('give a task request up this long after its at_s or its call [s]'))
        pv = lambda name: self.get_parameter(name).value  # noqa: E731
        try:
            self.limits = declare_limits(self)
            self.scn = load_scenario(pv('scenario'), limits=self.limits)
            self.world = build_world(self.scn, str(pv('world') or DEFAULT_WORLD), int(pv('seed')))
            self.reporter = Reporter(self.world, model_from_params(pv), int(pv('seed')))
            self.truth_rate = float(pv('truth_rate_hz'))
            if not (math.isfinite(self.truth_rate) and self.truth_rate > 0):
                raise InputError(f'truth_rate_hz must be a finite number > 0, not {self.truth_rate!r}')
            self.task_timeout = float(pv('task_service_timeout_s'))
            if not (math.isfinite(self.task_timeout) and self.task_timeout > 0):
                raise InputError(f'task_service_timeout_s must be a finite number > 0, not {self.task_timeout!r}')
            self.pending: list[TaskRequest] = load_task_requests(pv('tasks_file')) if pv('tasks_file') else []
        except (InputError, ValueError, OSError) as exc:
            raise SystemExit(f'isac_world: {exc}')
        self.next_truth, self.next_report = 0, 0
        self.in_flight: tuple[TaskRequest, float] | None = None   # (request, plan time of its call)
        self.truth_pub = self.create_publisher(UserPositions, topics.WORLD_USERS, qos_for(topics.WORLD_USERS))
        self.report_pub = self.create_publisher(UserReports, topics.USER_REPORTS, qos_for(topics.USER_REPORTS))
        # the clock's ticks in order (one group); the service's answers beside them (never waited on)
        self.create_subscription(Clock, topics.CLOCK, self.on_clock, qos_for(topics.CLOCK),
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.task_client = (self.create_client(AddSensingTask, topics.ADD_SENSING_TASK,
                                               callback_group=ReentrantCallbackGroup()) if self.pending else None)
        m = self.reporter.model
        self.get_logger().info(
            f'isac_world ready: world {self.world.profile} (seed {self.world.seed}), M={self.world.num_users} users; '
            f'truth {self.truth_rate:g} Hz, reports every {m.period_s:g} s, latency {m.latency_s:g} s, '
            f'noise {m.noise_m:g} m, dropout {m.dropout:g}')

    def on_clock(self, msg: Clock) -> None:
        t = plan_time(msg.clock)
        if not math.isfinite(t):
            return
        last = min(int(math.floor(t * self.truth_rate + 1e-9)) + 1 if t >= 0 else 0,
                   self.next_truth + MAX_TICKS_PER_CLOCK)
        for j in range(self.next_truth, last):
            self.truth_pub.publish(self.truth_msg(j / self.truth_rate))
        self.next_truth = max(self.next_truth, last)
        last = min(self.reporter.model.ticks_through(t), self.next_report + MAX_TICKS_PER_CLOCK)
        for k in range(self.next_report, last):
            self.report_pub.publish(self.reports_msg(k))
        self.next_report = max(self.next_report, last)
        if self.pending or self.in_flight:
            self.send_tasks(t)

    # -- sensing tasks of the world (the planner answers) ---------------------------------
    def send_tasks(self, t: float) -> None:
        """Send the next due request (one in flight at a time: the planner sees them in order)."""
        log = self.get_logger()
        if self.in_flight is not None:
            req, t_call = self.in_flight
            if t <= t_call + self.task_timeout:
                return
            log.warning(f'sensing task {req.task_id}: no answer from {topics.ADD_SENSING_TASK} within '
                        f'{self.task_timeout:g} s of its call at t={t_call:.3f} s; carrying on')
            self.in_flight = None
        while self.pending and self.pending[0].at_s <= t:
            req = self.pending[0]
            if self.task_client.service_is_ready():
                self.pending.pop(0)
                self.in_flight = (req, t)
                future = self.task_client.call_async(self.task_msg(req))
                future.add_done_callback(lambda f, r=req, tc=t: self.on_task_answer(r, tc, f))
                return
            if t <= req.at_s + self.task_timeout:
                return          # not yet: tried again at the next clock
            log.warning(f'sensing task {req.task_id} (at {req.at_s:g} s): {topics.ADD_SENSING_TASK} not available '
                        f'within {self.task_timeout:g} s; not sent, carrying on')
            self.pending.pop(0)

    def on_task_answer(self, req: TaskRequest, t_call: float, future) -> None:
        if self.in_flight is None or self.in_flight[0] is not req:
            return              # given up on already (logged then)
        self.in_flight = None
        log = self.get_logger()
        try:
            ans = future.result()
        except Exception as exc:   # noqa: BLE001 - a failed call is an answer to log, not a crash
            log.warning(f'sensing task {req.task_id}: call failed: {exc}')
            return
        if ans.accepted:
            log.info(f'sensing task {req.task_id} (sent at t={t_call:.3f} s): accepted, first slot {ans.first_slot}'
                     + (f' ({ans.reason})' if ans.reason else ''))
        else:
            log.warning(f'sensing task {req.task_id} (sent at t={t_call:.3f} s): refused: {ans.reason}')

    @staticmethod
    def task_msg(req: TaskRequest) -> AddSensingTask.Request:
        msg = AddSensingTask.Request(task_id=req.task_id, gain_threshold_dbm=req.gain_threshold_dbm,
                                     start_s=req.start_s, end_s=req.end_s)
        if req.is_rectangle:
            msg.center = Point(x=req.center[0], y=req.center[1], z=0.0)
            msg.size_x_m, msg.size_y_m, msg.grid_spacing_m = req.size_x_m, req.size_y_m, req.grid_spacing_m
        else:
            msg.points = [Point(x=x, y=y, z=0.0) for x, y in req.points]
        return msg

    def truth_msg(self, t: float) -> UserPositions:
        msg = UserPositions()
        msg.header.stamp, msg.header.frame_id = _stamp(t), 'map'
        p, v, here = self.world.positions(t), self.world.velocities(t), self.world.present(t)
        msg.user_ids = list(range(self.world.num_users))
        msg.present = [bool(x) for x in here]
        msg.positions = [Point(x=float(x), y=float(y), z=0.0) for x, y in p]
        msg.velocities = [Vector3(x=float(x), y=float(y), z=0.0) for x, y in v]
        return msg

    def reports_msg(self, k: int) -> UserReports:
        msg = UserReports()
        msg.header.stamp, msg.header.frame_id = _stamp(self.reporter.model.receipt_time(k)), 'map'
        for r in self.reporter.tick(k):
            msg.reports.append(UserReport(
                user_id=r.user_id, present=r.present, report_stamp=_stamp(r.t_report),
                position=Point(x=float(r.position[0]), y=float(r.position[1]), z=0.0),
                covariance=[float(c) for c in r.covariance.ravel()]))
        return msg


def main(args: list[str] | None = None) -> None:
    run_node(WorldNode, args=args)


if __name__ == '__main__':
    main()
