"""The beamformer node: the ``/isac_beamformer/solve`` service (per-slot SCA + SDR beams at
given positions) and, in flight, the beams in force on ``/isac/beamforming``.

beam_mode ``planned`` (the paper): the beams of the latched plan ``/isac/plan/beamforming``.
beam_mode ``online`` (beyond the paper): re-solved at the measured position from
``/uav/odometry`` at each slot start, warm-started from the planned slot, for the slot's world
(:meth:`BeamformerNode.slot_world`): the users where their reports on ``isac/users`` predict
them at the slot (isac_common.user_prediction; absent users get no beam; the scenario's users
until a report arrives) and the slot's sensing points (:meth:`BeamformerNode.slot_targets`).
The service honours a request's per-slot users and targets (SolveBeamforming's slot_* fields).
beam_mode ``online`` serves the sensing tasks of the latched ``isac/sensing/tasks`` (issue 26): each
slot is solved for the union of the tasks active in it (``slot_targets``; the scenario's targets until
a task message arrives); ``planned`` keeps the plan's beams (added tasks are then only measured).
A slot's beams are published once, when the first odometry sample inside it arrives; the
plant's lock-step mode waits for them, which makes online runs machine-independent.

What one request may cost is bounded (the node's limit parameters, isac_common.limits): the
position count and a scenario override's sizes are checked before anything is built; a
request runs at most ``max_request_s`` (checked between slot chunks, the pool is terminated);
at most ``max_concurrent_requests`` run at once, ``max_queued_requests`` more wait in FIFO order
of arrival (isac_beamformer.request_queue: the service callback is a coroutine that waits on a
future completed by the queue's own solver threads, so no executor thread is held by a request);
beyond the queue a request is answered "busy" at once, and one that waited longer than
``max_queue_wait_s`` is answered "busy" with the wait it had. Every message taken from the graph is validated (isac_common.validation):
a bad one is logged once per topic and dropped.
"""
from __future__ import annotations

import copy
import threading
import time
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.task import Future

from isac_beamformer import slot_solver, world_solve
from isac_beamformer.conversions import (beams_from_msg, scenario_from_msg, sensing_tasks_from_msg, slot_to_msg,
                                        slot_worlds_from_request)
from isac_beamformer.request_queue import MAX_CONCURRENT, RequestQueue, Ticket, check_service_limits
from isac_common import topics, validation
from isac_common.accel import blas_threads
from isac_common.errors import InputError
from isac_common.limits import DEFAULT_LIMITS, Limits, declare_limits
from isac_common.qos import qos_for
from isac_common.scenario import load_scenario
from isac_common.slot_world import SlotWorld
from isac_common.user_prediction import DEFAULT_ACCEL_PSD, DEFAULT_INITIAL_SPEED_STD, HeldReports, UserPredictor
from isac_msgs.msg import BeamformingSchedule, ControlProfile, SensingTasks, SlotBeamforming, UserReports
from isac_msgs.srv import SolveBeamforming
from isac_common.node_runtime import run_node
from isac_common.simtime import plan_time, slot_of
from uav_dynamics_sim import vehicle_models



def validate_request(req: Any, num_antennas: int, num_users: int, limits: Limits = DEFAULT_LIMITS) -> str:
    """Empty string if the request is well formed and within ``limits``, else the reason."""
    try:
        validation.solve_request(req, num_antennas, num_users, limits)
    except InputError as exc:
        return str(exc)
    return ''


class BeamformerNode(Node):
    def __init__(self) -> None:
        super().__init__('isac_beamformer')
        self.declare_parameter('scenario', 'paper', ParameterDescriptor(
            description='shipped scenario name (paper, quick) or path to a scenario YAML', read_only=True))
        self.declare_parameter('beam_mode', 'planned', ParameterDescriptor(
            description='beams in force in flight: planned (the plan, as in the paper) or online '
                        '(re-solved at each slot start for the predicted slot path)'))
        self.declare_parameter('online_beam_position', 'slot', ParameterDescriptor(
            description='online mode: slot (beams over the slot path predicted from the measured state '
                        'and the plan\'s control, gains (12) at every point) or start (the measured point only)'))
        self.declare_parameter('workers', 2, ParameterDescriptor(
            description='processes used for a multi-position service request'))
        self.declare_parameter('sca_tolerance', 1e-4, ParameterDescriptor(
            description='SCA stop: relative change of the true weighted sum rate'))
        self.declare_parameter('max_sca_iterations', 60, ParameterDescriptor(
            description='cap on SCA iterations per slot'))
        self.declare_parameter('max_slot_sca_iterations', 12, ParameterDescriptor(
            description='cap on SCA iterations of a slot path (slot-integrated beams); a warm start resumes'))
        self.declare_parameter('max_request_s', 900.0, ParameterDescriptor(
            description='limit: wall seconds one service request may run; checked between slot chunks, '
                        'then the request gets an error response and its workers are stopped', read_only=True))
        self.declare_parameter('max_concurrent_requests', 2, ParameterDescriptor(
            description=f'limit: service requests solved at once (1..{MAX_CONCURRENT}); more wait in the '
                        'queue (max_queued_requests)', read_only=True))
        self.declare_parameter('max_queued_requests', 8, ParameterDescriptor(
            description='limit: service requests waiting (FIFO, in order of arrival) for a solver; one more '
                        'is answered "busy" at once', read_only=True,
            integer_range=[IntegerRange(from_value=0, to_value=1024, step=1)]))
        self.declare_parameter('max_queue_wait_s', 600.0, ParameterDescriptor(
            description='limit: seconds a request may wait in the queue; then it is answered "busy" with the '
                        'wait it had', read_only=True))
        self.declare_parameter('allow_scenario_override', True, ParameterDescriptor(
            description='accept a scenario inside a service request (within the limits)', read_only=True))
        self.declare_parameter('user_accel_psd', DEFAULT_ACCEL_PSD, ParameterDescriptor(
            description='online beams: white-acceleration spectral density q [m^2/s^3] per axis of the '
                        'users\' constant-velocity Kalman filters (isac_common.user_prediction)', read_only=True))
        self.declare_parameter('user_initial_speed_std', DEFAULT_INITIAL_SPEED_STD, ParameterDescriptor(
            description='online beams: prior std [m/s] of each velocity component of a new user track',
            read_only=True))
        try:
            self.limits = declare_limits(self)
            self.scenario = load_scenario(self.get_parameter('scenario').value, limits=self.limits)
            self.max_request_s = float(self.get_parameter('max_request_s').value)
            concurrent = int(self.get_parameter('max_concurrent_requests').value)
            queued = int(self.get_parameter('max_queued_requests').value)
            max_wait_s = float(self.get_parameter('max_queue_wait_s').value)
            check_service_limits(concurrent, queued, max_wait_s, self.max_request_s)
            self.users = UserPredictor(self.scenario.num_users,
                                       accel_psd=float(self.get_parameter('user_accel_psd').value),
                                       initial_speed_std=float(self.get_parameter('user_initial_speed_std').value))
        except (InputError, ValueError) as exc:
            raise SystemExit(f'isac_beamformer: {exc}')
        self.queue = RequestQueue(self.run_ticket, self.reply, concurrent=concurrent, queued=queued,
                                  max_wait_s=max_wait_s)
        self.stopping = threading.Event()
        self.drops = validation.DropLog(self.get_logger(), self.get_namespace())
        mode = self.get_parameter('beam_mode').value
        if mode not in ('planned', 'online'):
            raise SystemExit(f"isac_beamformer: beam_mode must be 'planned' or 'online', not {mode!r}")
        self.plan: BeamformingSchedule | None = None
        self.plan_revision = 0             # revision of self.plan's slots in force (0 = the initial plan)
        self.pending_revisions: list = []  # replans (revision > 0) waiting for their first slot
        self.revision_slots: dict = {}     # slot -> (revision, SlotBeamforming) of the revision in force
        self.profile: ControlProfile | None = None
        self.last_slot_published = -1
        self.last_odometry: Odometry | None = None
        self.reports = HeldReports(self.users)   # held for their receipt stamp (sim time)
        # reentrant: a request waiting for its solver (a suspended coroutine) holds no thread
        self.service_group = ReentrantCallbackGroup()
        self.flight_group = MutuallyExclusiveCallbackGroup()
        self.create_service(SolveBeamforming, topics.SOLVE_BEAMFORMING, self.on_solve,
                            callback_group=self.service_group)
        self.in_force_pub = self.create_publisher(SlotBeamforming, topics.BEAMFORMING, qos_for(topics.BEAMFORMING))
        self.create_subscription(BeamformingSchedule, topics.PLAN_BEAMFORMING, self.on_plan, qos_for(topics.PLAN_BEAMFORMING),
                                 callback_group=self.flight_group)
        self.create_subscription(Odometry, topics.ODOMETRY, self.on_odometry, qos_for(topics.ODOMETRY),
                                 callback_group=self.flight_group)
        self.create_subscription(ControlProfile, topics.PLAN_CONTROL_PROFILE, self.on_profile,
                                 qos_for(topics.PLAN_CONTROL_PROFILE), callback_group=self.flight_group)
        # the users as the UAV hears them (never the ground truth isac/world/users)
        self.create_subscription(UserReports, topics.USER_REPORTS, self.on_user_reports,
                                 qos_for(topics.USER_REPORTS), callback_group=self.flight_group)
        self.sensing_tasks: list | None = None    # the latched task set (None: none received yet)
        self.create_subscription(SensingTasks, topics.SENSING_TASKS, self.on_sensing_tasks,
                                 qos_for(topics.SENSING_TASKS), callback_group=self.flight_group)
        self.get_logger().info(f'isac_beamformer ready: scenario {self.scenario.name}, '
                               f'N={self.scenario.num_antennas}, M={self.scenario.num_users}, '
                               f'J={self.scenario.num_targets}, beam_mode {mode}')

    def solver_options(self, gain_margin: float = -1.0) -> slot_solver.SolverOptions:
        """The node's solver options; ``gain_margin`` >= 0 (a request's) replaces the default
        design margin of the slot paths' gains."""
        kw = dict(path_gain_margin=float(gain_margin)) if gain_margin >= 0 else {}
        return slot_solver.SolverOptions(rel_tol=float(self.get_parameter('sca_tolerance').value),
                                         max_iterations=int(self.get_parameter('max_sca_iterations').value),
                                         max_slot_iterations=int(self.get_parameter('max_slot_sca_iterations').value),
                                         **kw)

    def on_shutdown(self) -> None:
        self.stopping.set()   # a running request stops at its next check
        self.queue.close()    # waiting ones are answered 'shutting down'

    # -- service -------------------------------------------------------------------------
    async def on_solve(self, req: SolveBeamforming.Request, resp: SolveBeamforming.Response):
        """Checked at once (a bad request is not queued); then queued (request_queue) and
        answered when a solver thread has solved it: the coroutine waits on a future, so no
        executor thread is held while the request waits or is solved."""
        t0 = time.monotonic()
        try:
            job = self.prepare(req)
        except InputError as exc:
            resp.success, resp.message = False, str(exc)
            self.get_logger().warning(f'solve request rejected: {resp.message}')
            return resp
        done = Future(executor=self.executor)
        done.add_done_callback(lambda _f: None)   # a done callback wakes the executor: this task resumes
        job.update(req=req, resp=resp, done=done)
        ticket = self.queue.submit(job)
        if isinstance(ticket, str):
            resp.success, resp.message = False, ticket
            self.drops.drop(topics.SOLVE_BEAMFORMING + ' (busy)', resp.message)
            return resp
        running, waiting = self.queue.state()
        self.get_logger().info(f'solve request #{ticket.number} admitted ({len(req.positions)} positions, '
                               f'{time.monotonic() - t0:.3f} s to check): {running} solving, {waiting} waiting')
        return await done

    def reply(self, ticket: Ticket, message: str) -> None:
        """Answer a queued request without solving it (its wait ran out, or shutdown)."""
        resp = ticket.job['resp']
        resp.success, resp.message = False, message
        self.get_logger().warning(f'solve request #{ticket.number}: {message}')
        ticket.job['done'].set_result(resp)

    def run_ticket(self, ticket: Ticket) -> None:
        """A solver thread: solve a request and complete its future (whatever the solver did)."""
        job = ticket.job
        try:
            resp = self.solve(ticket, **{k: job[k] for k in ('scn', 'positions', 'warm', 'resp', 'req', 'worlds')})
        except Exception as exc:  # the service must answer, whatever the solver did
            resp = job['resp']
            resp.success, resp.message = False, f'solver error: {type(exc).__name__}: {exc}'
            self.get_logger().error(resp.message)
        job['done'].set_result(resp)

    def prepare(self, req: SolveBeamforming.Request) -> dict:
        """The scenario, positions and warm starts of a request, or InputError (sizes first:
        nothing is built from a request over the limits)."""
        scn = self.scenario
        self.limits.check('max_positions_per_request', 'positions', len(req.positions))
        if req.scenario.num_antennas > 0:
            if not self.get_parameter('allow_scenario_override').value:
                raise InputError('scenario overrides are refused (parameter allow_scenario_override)')
            validation.scenario_sizes(req.scenario, self.limits)
            try:
                scn = scenario_from_msg(req.scenario, self.scenario, limits=self.limits)
            except InputError as exc:
                raise InputError(f'invalid scenario override: {exc}') from None
        validation.solve_request(req, scn.num_antennas, scn.num_users, self.limits)
        positions = np.array([[p.x, p.y] for p in req.positions])
        pps = max(1, int(req.positions_per_slot))
        if pps > 1:   # slot paths (P, K, 2): slot-integrated beams
            positions = positions.reshape(-1, pps, 2)
        warm = [beams_from_msg(ws) if ws.w_real else None for ws in req.warm_start] if req.warm_start else None
        worlds = slot_worlds_from_request(req, scn)   # None: the scenario's users and targets everywhere
        return dict(scn=scn, positions=positions, warm=warm, worlds=worlds)

    def solve(self, ticket: Ticket, scn: Any, positions: np.ndarray, warm: Any,
              resp: SolveBeamforming.Response, req: SolveBeamforming.Request,
              worlds: list[SlotWorld] | None = None) -> SolveBeamforming.Response:
        t0 = time.monotonic()
        self.get_logger().info(f'solve request #{ticket.number}: solving {len(req.positions)} positions '
                               f'({len(positions)} slots) after {ticket.waited_s:.1f} s in the queue')
        deadline = t0 + self.max_request_s
        try:
            results = world_solve.solve_world_schedule(
                scn, positions, worlds, warm_starts=warm, workers=int(self.get_parameter('workers').value),
                options=self.solver_options(req.gain_margin),
                should_stop=lambda: self.stopping.is_set() or time.monotonic() > deadline)
        except slot_solver.SolveCancelled:
            resp.success = False
            resp.message = ('shutting down' if self.stopping.is_set() else
                            f'request stopped after {time.monotonic() - t0:.1f} s: over the limit '
                            f'max_request_s = {self.max_request_s:g} ({len(positions)} positions)')
            self.get_logger().warning(f'solve request #{ticket.number}: {resp.message}')
            return resp
        starts = list(req.slot_start_s) or [0.0] * len(results)
        ends = list(req.slot_end_s) or [0.0] * len(results)
        for i, (res, pos) in enumerate(zip(results, positions)):
            m = slot_to_msg(res, i, pos.reshape(-1, 2)[0], scn, starts[i], ends[i])
            m.header.stamp = self.get_clock().now().to_msg()
            resp.slots.append(m)
        bad = [i for i, r in enumerate(results) if r.status != 'optimal']
        resp.success = not bad
        resp.message = (f'{len(results)} slots in {time.monotonic() - t0:.2f} s' if not bad else
                        f'{len(bad)} of {len(results)} slots not optimal: ' +
                        '; '.join(f'slot {i}: {results[i].status} {results[i].message}' for i in bad[:5]))
        self.get_logger().info(f'solve request #{ticket.number}: {resp.message}')
        return resp

    # -- beams in force ------------------------------------------------------------------
    def on_plan(self, msg: BeamformingSchedule) -> None:
        scn = self.scenario
        if self.drops.admit(topics.PLAN_BEAMFORMING, validation.beamforming_schedule, msg, scn.num_antennas,
                            scn.num_users, scn.num_slots, self.limits) is validation.DROPPED:
            return
        if msg.revision > 0:            # a replan: in force from its first slot, if not entered yet
            if self.plan is None or msg.first_slot <= self.last_slot_published:
                self.get_logger().warning(f'beam schedule revision {msg.revision} ignored: slot {msg.first_slot} '
                                          'already served (or no plan)')
                return
            self.pending_revisions.append(msg)
            return
        self.plan = msg
        self.plan_revision, self.pending_revisions, self.revision_slots = 0, [], {}
        self.last_slot_published = -1
        self.get_logger().info(f'beamforming plan received: {len(msg.slots)} slots ({msg.scheme})')
        # the plan's topics arrive in either order with the flight's first odometry sample (the plant
        # starts on the waypoints and, lock-stepped, publishes nothing more until slot 0's beams are
        # in force): a sample seen before the plan sets the beams of its slot now
        if self.last_odometry is not None:
            self.on_odometry(self.last_odometry)

    def on_odometry(self, msg: Odometry) -> None:
        xy = self.drops.admit(topics.ODOMETRY, validation.odometry_position, msg)
        if xy is validation.DROPPED:
            return
        pos = np.array(xy)
        self.last_odometry = msg
        if self.plan is None:
            return
        slots = self.plan.slots
        dur = self.scenario.horizon_s / len(slots)
        if plan_time(msg.header.stamp) < -1e-9:
            return
        slot = slot_of(plan_time(msg.header.stamp), dur, len(slots))
        if slot <= self.last_slot_published:
            return
        planned = self.planned_slot(slot)
        if self.get_parameter('beam_mode').value == 'online':
            self.apply_reports(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)
            out = self.solve_online(slot, pos, planned, msg, (slot + 1) * dur - plan_time(msg.header.stamp),
                                    t_plan=plan_time(msg.header.stamp))
        else:
            out = copy.deepcopy(planned)
            out.status = 'planned'
        out.slot = slot
        out.revision = self.plan_revision
        out.slot_start_s = slot * dur
        out.slot_end_s = (slot + 1) * dur
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'map'
        self.in_force_pub.publish(out)
        self.last_slot_published = slot

    def planned_slot(self, slot: int) -> SlotBeamforming:
        """The planned beams of ``slot`` in the revision in force: the newest received revision whose
        first slot is at or before ``slot`` (a late one was refused in on_plan)."""
        due = [m for m in self.pending_revisions if m.first_slot <= slot]
        if due:
            rev = max(due, key=lambda m: m.revision)
            self.pending_revisions = [m for m in self.pending_revisions if m.first_slot > slot]
            if rev.revision > self.plan_revision:
                self.plan_revision = int(rev.revision)
                for i, s in enumerate(rev.slots):
                    self.revision_slots[int(rev.first_slot) + i] = s
                self.get_logger().info(f'beams of plan revision {rev.revision} in force from slot {rev.first_slot}')
        if slot in self.revision_slots:
            return self.revision_slots[slot]
        return self.plan.slots[slot]

    def on_profile(self, msg: ControlProfile) -> None:
        if self.drops.admit(topics.PLAN_CONTROL_PROFILE, validation.control_profile, msg,
                            self.limits, vehicle_models.profile_sizes()) is validation.DROPPED:
            return
        self.profile = msg

    def on_user_reports(self, msg: UserReports) -> None:
        """Held until the flight reaches their receipt stamp (:meth:`apply_reports`): a slot's beams
        use the reports received by its first odometry sample in sim time, however early a report
        reached this node."""
        reports = self.drops.admit(topics.USER_REPORTS, validation.user_reports, msg, self.scenario.num_users,
                                   self.limits)
        if reports is validation.DROPPED or not reports:
            return
        if not self.reports.pending and not self.users.has_reports:
            self.get_logger().info('user reports received: online beams for the users\' predicted positions')
        self.reports.hold(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, reports)

    def apply_reports(self, until_sim_s: float) -> None:
        """Feed the user filters the held reports received at or before sim time ``until_sim_s``
        (in order of receipt; each measured at its report stamp, plan time)."""
        self.reports.apply(until_sim_s)

    def slot_users(self, t_plan: float) -> tuple[np.ndarray, np.ndarray]:
        """(positions (M, 2), weights (M,), 0 = absent) of the users at plan time ``t_plan``: their
        reports' constant-velocity prediction; the scenario's users until a report arrives."""
        scn = self.scenario
        if not self.users.has_reports:
            return scn.users, scn.user_weights
        return self.users.world_at(t_plan, scn.users, scn.user_weights)

    def slot_world(self, slot: int, t_from_s: float | None = None) -> SlotWorld:
        """The world the beams of ``slot`` are designed for: the users predicted at the midpoint of
        the slot's remaining part [max(slot start, t_from_s), slot end] (plan time; users are held
        over a slot in (P2.2n), and the midpoint halves the largest displacement over it), and
        :meth:`slot_targets`.  InputError if no user is present."""
        dur = self.scenario.slot_duration_s
        a, b = slot * dur, (slot + 1) * dur
        a = a if t_from_s is None else min(max(a, t_from_s), b)
        users, weights = self.slot_users(0.5 * (a + b))
        targets, thresholds = self.slot_targets(slot)
        return SlotWorld(users=users, user_weights=weights, targets=targets, gain_thresholds_w=thresholds)

    def predicted_path(self, slot: int, pos: np.ndarray, odom: Odometry | None, remaining_s: float) -> np.ndarray:
        """The rest of the slot's path: the model rolled out from the measured state with the plan's
        control of the slot held (feed-forward prediction, uav_dynamics_sim.predict); the measured
        point alone without a dynamic plan (P0) or in online_beam_position 'start'."""
        prof = self.profile
        if (odom is None or prof is None or not vehicle_models.known(prof.model) or prof.num_controls == 0
                or self.get_parameter('online_beam_position').value != 'slot'):
            return pos
        from uav_dynamics_sim.predict import predict_positions, quaternion_to_euler
        spec = vehicle_models.get(prof.model)
        model = spec.make(self.scenario.vehicle_params())
        nu = int(prof.num_controls)
        n = min(max(slot - (int(prof.first_slot) if prof.revision > 0 else 0), 0), len(prof.values) // nu - 1)
        u = np.asarray(prof.values[n * nu:(n + 1) * nu], float)
        o, tw = odom.pose.pose.orientation, odom.twist.twist
        x0 = spec.state_from_measurement(pos, [tw.linear.x, tw.linear.y], quaternion_to_euler(o.x, o.y, o.z, o.w),
                                         [tw.angular.x, tw.angular.y, tw.angular.z])
        dt = float(prof.integration_step_s) or float(self.scenario.vehicle_params().integration_step_s)
        steps = int(round(max(remaining_s, 0.0) / dt))
        if steps < 1:
            return pos
        return predict_positions(model, x0, u, dt, steps)

    def solve_online(self, slot: int, pos: np.ndarray, planned: SlotBeamforming, odom: Odometry | None = None,
                     remaining_s: float = 0.0, t_plan: float | None = None) -> SlotBeamforming:
        warm = beams_from_msg(planned)  # (w, G_d) of the planned slot
        try:
            world = self.slot_world(slot, t_plan)
        except InputError as exc:      # e.g. every user absent: nobody to serve, keep the plan
            self.get_logger().warning(f'online slot {slot}: {exc}; keeping the planned beams')
            out = copy.deepcopy(planned)
            out.status, out.message = 'planned', f'no slot world: {exc}'
            return out
        try:
            path = self.predicted_path(slot, pos, odom, remaining_s)
        except ValueError as exc:      # a diverged prediction: the measured point only
            self.get_logger().warning(f'online slot {slot}: {exc}; beams for the measured point')
            path = pos
        res = world_solve.solve_world_slot(self.scenario, world, path, warm_start=warm, options=self.solver_options())
        if res.status != 'optimal':
            self.get_logger().warning(f'online slot {slot}: {res.status} ({res.message}); '
                                      'keeping the planned beams')
            out = copy.deepcopy(planned)
            out.status = 'planned'
            out.message = f'online solve {res.status}: {res.message}'
            return out
        out = slot_to_msg(res, slot, pos, self.scenario)
        out.target_gains_w = out.target_gains_w[:self.scenario.num_targets]   # task 0 first: the scenario's targets
        return out

    # -- sensing tasks (issue 26) ----------------------------------------------------------
    def on_sensing_tasks(self, msg: SensingTasks) -> None:
        tasks = self.drops.admit(topics.SENSING_TASKS, sensing_tasks_from_msg, msg, self.scenario,
                                 self.limits.max_targets * self.scenario.num_slots)
        if tasks is not validation.DROPPED:
            self.sensing_tasks = tasks
            self.get_logger().info(f'sensing tasks: {[t.task_id for t in tasks]}')

    def slot_targets(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """(targets (J, 2), thresholds (J,)) the beams of ``slot`` serve: the points of the tasks active
        in it (isac_common.sensing_tasks.targets_for_slot), the scenario's before any task message."""
        from isac_common.sensing_tasks import targets_for_slot
        if self.sensing_tasks is None:
            return np.asarray(self.scenario.targets, float), np.asarray(self.scenario.gain_thresholds_w, float)
        return targets_for_slot(self.sensing_tasks, slot, self.scenario)


def main(args: list[str] | None = None) -> None:
    # One OpenBLAS thread: the node is one of several processes on the machine's cores, and
    # OpenBLAS's busy-waiting threads made an in-process slot solve ~7x dearer in CPU there
    # (isac_common.accel.blas_threads).  One executor thread for the flight group, one for the
    # service (its callbacks only check and queue: the solver threads are the queue's own).
    with blas_threads(1):
        run_node(BeamformerNode, threads=2, args=args)


if __name__ == '__main__':
    main()
