"""The world node: the ground truth of the ground users on sim time and their reports (issue 26).

Thin wiring around :mod:`isac_common.world` (the tracks of scenario x profile x seed),
:mod:`isac_common.reports` (period, latency, noise, dropout) and :mod:`.messages`. Driven by
``/clock`` (the plant's sim time): at every truth tick ``j / truth_rate_hz`` the clock has reached it
publishes ``isac/world/users`` (UserPositions), at every receipt tick ``k report_period_s``
``isac/users`` (UserReports). Ticks are on a fixed grid from plan time 0 and published in order, each
exactly once, whatever the clock's sample rate: the bag's world does not depend on the machine's
load. Nothing is published before the flight's clock runs.

With ``tasks_file`` (``isac mission --tasks``, :mod:`isac_common.task_requests`) each sensing-task
request goes to the planner's ``isac/sensing/add_task`` once the clock reaches its ``at_s``, one at a
time in the file's order (asynchronously: the executor is never blocked); the answer is logged. A
service not available by ``at_s + task_service_timeout_s`` (or silent that long after the call) is
logged once and the request dropped; the node carries on.
"""
from __future__ import annotations

import math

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
from isac_common.simtime import plan_time
from isac_common.task_requests import TaskRequest, load_task_requests
from isac_common.world import DEFAULT_WORLD, build_world
from isac_msgs.msg import UserPositions, UserReports
from isac_msgs.srv import AddSensingTask
from isac_world.messages import reports_msg, task_msg, truth_msg
from isac_world.ticks import TickGrid, truth_ticks_through

def _ro(text: str) -> ParameterDescriptor:
    return ParameterDescriptor(description=text, read_only=True)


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
        self.truth_ticks = TickGrid(truth_ticks_through(self.truth_rate))
        self.report_ticks = TickGrid(self.reporter.model.ticks_through)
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
        for j in self.truth_ticks.due(t):
            self.truth_pub.publish(truth_msg(self.world, j / self.truth_rate))
        for k in self.report_ticks.due(t):
            self.report_pub.publish(reports_msg(self.reporter, k))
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
                future = self.task_client.call_async(task_msg(req))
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


def main(args: list[str] | None = None) -> None:
    run_node(WorldNode, args=args)


if __name__ == '__main__':
    main()
