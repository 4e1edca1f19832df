"""The beamformer node: the ``/isac_beamformer/solve`` service (per-slot SCA + SDR beams at given positions;
bounded and queued: :mod:`.solve_service`, :mod:`.request_queue`) and, in flight, the beams in force on
``/isac/beamforming``, published once per slot at its first odometry sample (the plant's lock-step waits for
them): beam_mode ``planned`` (the paper) those of the latched plan and its revisions (:mod:`.beams_in_force`),
``online`` re-solved at the measured position for the slot's predicted users and sensing tasks
(:mod:`.online_beams`). Every message taken from the graph is validated (isac_common.validation): a bad one is
logged once per topic and dropped. Parameters: :mod:`.beamformer_params`."""
from __future__ import annotations

import copy
import threading

import numpy as np
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.task import Future

from isac_beamformer import online_beams, solve_service
from isac_beamformer.beamformer_params import BeamformerConfig, parameters
from isac_beamformer.beams_in_force import PlannedBeams
from isac_beamformer.conversions import sensing_tasks_from_msg
from isac_beamformer.request_queue import RequestQueue
from isac_common import topics, validation
from isac_common.accel import blas_threads
from isac_common.errors import InputError
from isac_common.limits import declare_limits
from isac_common.node_runtime import declare, run_node
from isac_common.qos import qos_for
from isac_common.simtime import plan_time
from isac_msgs.msg import BeamformingSchedule, ControlProfile, SensingTasks, SlotBeamforming, UserReports
from isac_msgs.srv import SolveBeamforming
from uav_dynamics_sim import vehicle_models


class BeamformerNode(Node):
    def __init__(self) -> None:
        super().__init__('isac_beamformer')
        self.pv = pv = declare(self, parameters())
        try:
            self.limits = declare_limits(self)
            cfg = BeamformerConfig.from_params(pv, self.limits)
        except (InputError, ValueError) as exc:
            raise SystemExit(f'isac_beamformer: {exc}')
        self.scenario, self.stopping = cfg.scenario, threading.Event()
        self.drops = validation.DropLog(self.get_logger(), self.get_namespace())
        self.work = solve_service.SolveWork(self.scenario, self.limits, pv, cfg.max_request_s, self.stopping,
                                            lambda: self.get_clock().now().to_msg(), self.get_logger(), self.drops)
        self.queue = self.work.queue = RequestQueue(self.work.run, self.work.reply, concurrent=cfg.concurrent,
                                                    queued=cfg.queued, max_wait_s=cfg.max_wait_s)
        self.planned, self.world = PlannedBeams(), online_beams.OnlineWorld(self.scenario, cfg.users)
        self.profiles = online_beams.ProfilesByRevision()   # the plan's, for the online path prediction
        self.last_odometry: Odometry | None = None
        # reentrant: a request waiting for its solver (a suspended coroutine) holds no thread
        self.create_service(SolveBeamforming, topics.SOLVE_BEAMFORMING, self.on_solve,
                            callback_group=ReentrantCallbackGroup())
        self.in_force_pub = self.create_publisher(SlotBeamforming, topics.BEAMFORMING, qos_for(topics.BEAMFORMING))
        flight = MutuallyExclusiveCallbackGroup()   # user reports: never the ground truth isac/world/users
        for typ, name, cb in ((BeamformingSchedule, topics.PLAN_BEAMFORMING, self.on_plan),
                              (Odometry, topics.ODOMETRY, self.on_odometry),
                              (ControlProfile, topics.PLAN_CONTROL_PROFILE, self.on_profile),
                              (UserReports, topics.USER_REPORTS, self.on_user_reports),
                              (SensingTasks, topics.SENSING_TASKS, self.on_sensing_tasks)):
            self.create_subscription(typ, name, cb, qos_for(name), callback_group=flight)
        self.get_logger().info(f'isac_beamformer ready: scenario {self.scenario.name}, '
                               f'N={self.scenario.num_antennas}, M={self.scenario.num_users}, '
                               f'J={self.scenario.num_targets}, beam_mode {pv("beam_mode")}')

    def on_shutdown(self) -> None:
        self.stopping.set()   # a running request stops at its next check
        self.queue.close()    # waiting ones are answered 'shutting down'

    # -- service -------------------------------------------------------------------------
    async def on_solve(self, req: SolveBeamforming.Request, resp: SolveBeamforming.Response):
        """Checked at once, then queued (solve_service.SolveWork.admit) and answered when a solver
        thread has solved it: the coroutine waits on a future, so no executor thread is held."""
        done = self.work.admit(req, resp, lambda: Future(executor=self.executor))
        return resp if done is None else await done

    # -- beams in force ------------------------------------------------------------------
    def on_plan(self, msg: BeamformingSchedule) -> None:
        scn = self.scenario
        if self.drops.admit(topics.PLAN_BEAMFORMING, validation.beamforming_schedule, msg, scn.num_antennas,
                            scn.num_users, scn.num_slots, self.limits) is validation.DROPPED:
            return
        ignored = self.planned.take(msg)
        if ignored:
            self.get_logger().warning(ignored)
        elif msg.revision == 0:
            self.get_logger().info(f'beamforming plan received: {len(msg.slots)} slots ({msg.scheme})')
            # the plan and the flight's first odometry sample arrive in either order (the lock-stepped
            # plant waits for slot 0's beams): a sample seen before the plan sets its slot's beams now
            if self.last_odometry is not None:
                self.on_odometry(self.last_odometry)

    def on_odometry(self, msg: Odometry) -> None:
        xy = self.drops.admit(topics.ODOMETRY, validation.odometry_position, msg)
        if xy is validation.DROPPED:
            return
        pos, self.last_odometry, horizon = np.array(xy), msg, self.scenario.horizon_s
        slot = self.planned.due(msg.header.stamp, horizon)
        if slot is None:
            return
        planned, adopted = self.planned.slot(slot)
        if adopted is not None:
            self.get_logger().info(f'beams of plan revision {adopted.revision} in force from slot {adopted.first_slot}')
        if self.pv('beam_mode') == 'online':
            self.world.reports.apply(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            t, dur = plan_time(msg.header.stamp), horizon / len(self.planned.plan.slots)
            out = online_beams.solve_online(self.world, slot, pos, planned, self.profiles.in_force(self.planned.revision),
                                            msg, (slot + 1) * dur - t, t, self.pv('online_beam_position'),
                                            solve_service.solver_options(self.pv), self.get_logger().warning)
        else:
            out = copy.deepcopy(planned)
            out.status = 'planned'
        self.in_force_pub.publish(self.planned.in_force(out, slot, horizon, msg.header.stamp))
        self.planned.last_served = slot

    def on_profile(self, msg: ControlProfile) -> None:
        if self.drops.admit(topics.PLAN_CONTROL_PROFILE, validation.control_profile, msg,
                            self.limits, vehicle_models.profile_sizes()) is validation.DROPPED:
            return
        self.profiles.offer(msg)

    def on_user_reports(self, msg: UserReports) -> None:
        """Held until the flight reaches their receipt stamp (sim time), however early they arrive."""
        reports = self.drops.admit(topics.USER_REPORTS, validation.user_reports, msg, self.scenario.num_users,
                                   self.limits)
        if reports is validation.DROPPED or not reports:
            return
        if self.world.hold(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, reports):
            self.get_logger().info('user reports received: online beams for the users\' predicted positions')

    def on_sensing_tasks(self, msg: SensingTasks) -> None:
        tasks = self.drops.admit(topics.SENSING_TASKS, sensing_tasks_from_msg, msg, self.scenario,
                                 self.limits.max_targets * self.scenario.num_slots)
        if tasks is not validation.DROPPED:
            self.world.sensing_tasks = tasks
            self.get_logger().info(f'sensing tasks: {[t.task_id for t in tasks]}')


def main(args: list[str] | None = None) -> None:
    # one OpenBLAS thread (busy-waiting BLAS threads made a slot solve ~7x dearer: isac_common.accel);
    # one executor thread for the flight group, one for the service (the solvers are the queue's own)
    with blas_threads(1):
        run_node(BeamformerNode, threads=2, args=args)


if __name__ == '__main__':
    main()
