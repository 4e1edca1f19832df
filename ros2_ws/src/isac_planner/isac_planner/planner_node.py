"""The planner node: Algorithm 1 for the configured scheme (a plugin: isac_planner.schemes) on start
and on ``~/plan`` (std_srvs/Trigger) in a worker thread (:mod:`.planning_run`), beams from the
beamformer service (:mod:`.beamformer_calls`), progress on ``/isac/planner/status`` and the latched
plan topics (:mod:`.planner_outputs`). With ``replan: receding`` a replan thread
(:mod:`.replan_session`) replans from the flight (:mod:`.flight_feed`: odometry, applied control,
user reports; always the disturbance estimate) and publishes each revision. Sensing tasks:
:mod:`.task_service`, in their own callback group. Parameters: :mod:`.planner_params`.
"""
from __future__ import annotations

import threading
import time
from typing import Any, Optional

from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from isac_common import topics, validation
from isac_common.errors import InputError
from isac_common.limits import declare_limits
from isac_common.node_runtime import await_readers, declare, run_node
from isac_common.qos import LATEST_QOS, qos_for
from isac_msgs.msg import ControlInput, UserReports
from isac_msgs.srv import AddSensingTask, RemoveSensingTask, SolveBeamforming
from isac_planner import planning_run
from isac_planner.beamformer_calls import BeamformerCalls
from isac_planner.flight_feed import FlightFeed
from isac_planner.options import PlannerOptions
from isac_planner.planner_outputs import PlannerOutputs, output_topics
from isac_planner.planner_params import PlannerConfig, parameters
from isac_planner.replan_session import ReplanSession
from isac_planner.results import retry_progress
from isac_planner.task_service import TaskService


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__('planner')
        self.pv = pv = declare(self, parameters())
        try:
            self.limits = declare_limits(self)
            cfg = PlannerConfig.from_params(pv, self.limits)
        except (InputError, ValueError) as exc:
            raise SystemExit(f'planner: {exc}')
        self.scenario, self.replan_mode = cfg.scenario, cfg.replan_mode
        self.stop_event, self.run, self.result = threading.Event(), planning_run.RunSlot(), None
        self.group, log = ReentrantCallbackGroup(), self.get_logger()
        pubs = {name: self.create_publisher(typ, name, qos_for(name)) for typ, name in output_topics()}
        self.out = PlannerOutputs(pubs, self.scenario, lambda: str(pv('scheme')),
                                  lambda: self.get_clock().now().to_msg(), log)
        self.calls = BeamformerCalls(
            lambda: self.create_client(SolveBeamforming, topics.SOLVE_BEAMFORMING, callback_group=self.group),
            self.destroy_client, self.scenario, self.limits, pv, lambda: self.options().gain_margin,
            lambda text: self.out.progress(retry_progress(str(pv('scheme')), text,
                                                          time.monotonic() - self.run.started)),
            self.stop_event, log)
        self.create_service(Trigger, '~/plan', self.on_plan_request, callback_group=self.group)
        self.replan = ReplanSession(self.scenario, cfg.settings, self.options, cfg.observer, cfg.rescue, cfg.users)
        # PlannerStatus headers on sim time: the latest /clock (planner_outputs)
        self.create_subscription(Clock, topics.CLOCK, self.on_clock, qos_for(topics.CLOCK))
        self.replan_thread: Optional[threading.Thread] = None
        self.tasks = TaskService(self.scenario, self.limits, float(pv('task_check_budget_s')), self.out, log)
        feed = FlightFeed(self.replan, self.tasks, self.out, validation.DropLog(log, self.get_namespace()),
                          cfg.observer_every, self.scenario.num_users, self.limits)
        # odometry + applied control: the disturbance observer (always) and the replan session, one at a
        # time (the observer's samples in order); the newest sample, not a backlog (LATEST_QOS)
        flight = MutuallyExclusiveCallbackGroup()
        self.create_subscription(Odometry, topics.ODOMETRY, feed.on_odometry, LATEST_QOS, callback_group=flight)
        self.create_subscription(ControlInput, topics.CONTROL, feed.on_control, LATEST_QOS, callback_group=flight)
        if cfg.users is not None:   # the users as the UAV hears them (never the ground truth isac/world/users)
            self.create_subscription(UserReports, topics.USER_REPORTS, feed.on_user_reports,
                                     qos_for(topics.USER_REPORTS), callback_group=flight)
        readers = [n.strip() for n in str(pv('await_status_readers')).split(',') if n.strip()]
        if readers:
            log.info(f'waiting up to {pv("service_timeout_s"):g} s for readers of {topics.PLANNER_STATUS}: '
                     f'{", ".join(readers)}')
        missing = await_readers(self, pubs[topics.PLANNER_STATUS], readers, float(pv('service_timeout_s')))
        if missing:     # stand-alone graphs name none; a mission's recorder then misses early statuses
            log.warning(f'readers of {topics.PLANNER_STATUS} not matched: {", ".join(missing)}')
        self.out.scenario_msg()
        self.tasks.publish()       # the latched set: task 0 from the start
        task_group = MutuallyExclusiveCallbackGroup()   # answers computed in the callback, beside the planning
        self.create_service(AddSensingTask, topics.ADD_SENSING_TASK, self.tasks.on_add, callback_group=task_group)
        self.create_service(RemoveSensingTask, topics.REMOVE_SENSING_TASK, self.tasks.on_remove,
                            callback_group=task_group)
        log.info(f'planner ready: scenario {self.scenario.name}, scheme {pv("scheme")}')
        if pv('autostart'):
            self.run.start(self.plan_run)

    def on_shutdown(self) -> None:
        self.stop_event.set()   # a waiting beamformer call gives up
        self.replan.wake()

    def on_clock(self, msg: Any) -> None:
        self.out.sim_stamp = msg.clock   # one reference assignment: the worker threads read it as it is

    def options(self) -> PlannerOptions:
        return PlannerOptions.from_params(self.pv)

    def on_plan_request(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        started = self.run.start(self.plan_run)
        resp.success = started
        resp.message = f'planning {self.pv("scheme")} started' if started else 'already planning'
        return resp

    def publish_plan(self, res: Any) -> None:
        self.out.plan(res)
        self.tasks.plan_published(res)   # the plan in force's positions for the sensing-task check

    def plan_run(self) -> None:
        """The worker thread of one planning run; then, with replan receding, the replan thread."""
        try:
            beamform = self.calls.beamform if self.pv('use_beamformer_service') else None
            res, accepted = planning_run.execute(
                self.scenario, self.pv('scheme'), self.options(), beamform, self.out, self.run, self.publish_plan,
                self.pv('plan_cache_dir'), self.pv('plan_cache_key'), self.get_logger())
            self.result = res if res is not None else self.result
            if accepted and self.replan_mode == 'receding':
                self.replan.begin(res)
                self.replan_thread = threading.Thread(target=self.replan.loop, daemon=True, args=(
                    self.stop_event, self.publish_plan, self.out.replan, self.get_logger().debug))
                self.replan_thread.start()
                cfg = self.replan.settings
                self.get_logger().info(f'receding-horizon replanning on: every {cfg.every_slots} slot(s), window '
                                       f'{cfg.horizon_slots} slots')
        finally:
            self.run.end()      # also after an unexpected error (a no-op once the run ended)


def main(args: Optional[list[str]] = None) -> None:
    run_node(PlannerNode, threads=4, args=args)   # the fourth: sensing-task answers (their own group)


if __name__ == '__main__':
    main()
