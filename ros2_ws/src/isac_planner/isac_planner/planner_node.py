"""The planner node: runs Algorithm 1 for the configured scheme (a plugin: isac_planner.schemes) on start and
on ``~/plan`` (std_srvs/Trigger), asking the beamformer service for the per-slot beams.

Planning runs in a worker thread; the beamformer is called with ``call_async`` and the
worker waits on the future, so the executor keeps spinning (no deadlock) and status
messages flow while the solver works.  An answer "busy" (the service's queue is full, or the
request waited over its max_queue_wait_s) is retried after 1 s, doubling to 8 s, each retry a
status (phase ``beamforming``), until ``call_timeout_s`` from the first call; then the plan
fails with the last busy answer as its reason. Progress on ``/isac/planner/status`` at every outer
and inner iteration; at the end the latched plan: ``/isac/plan/control_profile`` first,
then ``/isac/plan/waypoints`` (same header stamp: the plant pairs them),
``/isac/plan/path`` and ``/isac/plan/beamforming``.

Receding-horizon replanning (``replan: receding``, P1/P2): once the plan is published, a replan
thread (:mod:`isac_planner.replan_session`: boundaries, prediction, deadline, outcomes; the window
problem :mod:`isac_planner.receding`) replans from the odometry on ``/uav/odometry`` and publishes
each revision in time on the latched plan topics; each replan's latency and outcome is a
PlannerStatus (phase ``replanning``).  The replan thread never blocks the executor.  A rescue
re-plan of the remainder (:mod:`isac_planner.rescue`: a saturating or diverging flight, seen on
the odometry and the rotors' speeds of ``/uav/control``) reports its trigger and outcome as a
PlannerStatus of phase ``rescue`` (an unreachable goal: outcome ``infeasible`` with the reason).

Users (beyond the paper, issue 26): the node listens to ``isac/users`` (the users' reports, never
the ground truth ``isac/world/users``) and, with ``plan_with_reports``, the replan session keeps the
same constant-velocity filters as the beamformer (``user_accel_psd``, ``user_initial_speed_std``:
isac_common.user_prediction): windows and remainders plan for the users predicted at their slots,
and a user leaving or rejoining requests a remainder re-plan (PlannerStatus phase ``remainder``).

Disturbance estimate (every mission, replanning or not): the odometry and the applied control
(``/uav/control``) feed the disturbance observer of the replan session
(:mod:`uav_dynamics_sim.disturbance_observer`); every ``observer_publish_every``-th odometry sample
its estimate (force [N] with covariance) goes out on ``/uav/disturbance_estimate``.  Both are
read with ``isac_common.qos.LATEST_QOS`` (the newest sample: on a loaded machine the planner skips
samples rather than lag the flight).  The planner
owns it because it is an estimate from the *measured* state and the applied control (what the
plant publishes, never its internal truth) and the replanner is its consumer.

Sensing tasks (issue 26): the planner owns them (:class:`isac_planner.task_check.TaskBook`: task 0 is the
scenario's area). ``isac/sensing/add_task`` / ``isac/sensing/remove_task`` (their own mutually exclusive
callback group; the answer is computed in the callback, bounded by ``task_check_budget_s`` of solver
time, and holds neither the plan nor the plant) accept or refuse with a one-line reason; every
decision is a PlannerStatus of phase ``sensing_task`` (recorded: the metrics list refusals), and every
change republishes the latched ``isac/sensing/tasks``.
"""
from __future__ import annotations

import dataclasses
import threading
import time
import traceback
import pathlib
from typing import Any, Optional

import numpy as np
from nav_msgs.msg import Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from std_srvs.srv import Trigger

from isac_beamformer.conversions import scenario_to_msg
from isac_beamformer.request_queue import backoff_delays, is_busy
from isac_common import topics, validation
from isac_common.qos import LATEST_QOS, qos_for
from isac_common.errors import InputError
from isac_common.limits import declare_limits
from isac_common.scenario import load_scenario
from isac_common.user_prediction import DEFAULT_ACCEL_PSD, DEFAULT_INITIAL_SPEED_STD, UserPredictor
from isac_msgs.msg import (BeamformingSchedule, ControlInput, ControlProfile, DisturbanceEstimate, PlannerStatus,
                           Scenario as ScenarioMsg, UserReports, Waypoints)
from isac_msgs.msg import SensingTasks
from isac_msgs.srv import AddSensingTask, RemoveSensingTask, SolveBeamforming
from isac_common.node_runtime import run_node
from isac_planner import plan_cache
from isac_planner.moving_users import planning_users
from isac_planner.conversions import (as_published, control_profile_msg, disturbance_estimate_msg, path_msg,
                                      progress_line, replan_status_msg, schedule_msg, slots_from_response, solve_request,
                                      status_msg, task_status_msg, waypoints_msg)
from isac_beamformer.conversions import sensing_tasks_to_msg
from isac_planner.task_check import TaskBook
from isac_planner import schemes
from isac_planner.options import PlannerOptions
from isac_planner.replan_session import ReplanReport, ReplanSession, ReplanSettings, check_planner_config
from isac_planner.rescue import RescueSettings
from isac_planner.results import failed_progress, final_progress, retry_progress
from uav_dynamics_sim.disturbance_observer import DEFAULTS as OBSERVER_DEFAULTS, ObserverSettings


class BeamformerUnavailable(RuntimeError):
    pass


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__('planner')
        d = self.declare_parameter
        d('scenario', 'paper', ParameterDescriptor(description='scenario name or YAML path', read_only=True))
        d('scheme', schemes.DEFAULT_SCHEME, ParameterDescriptor(
            description=f'the Algorithm 1 scheme, a plugin of entry point group {schemes.GROUP}: {", ".join(schemes.names())}'))
        d('autostart', True, ParameterDescriptor(description='plan once on start'))
        d('use_beamformer_service', True, ParameterDescriptor(
            description='beams from /isac_beamformer/solve (else the library in-process)'))
        d('service_timeout_s', 60.0, ParameterDescriptor(
            description='wait this long for the beamformer service before failing'))
        d('call_timeout_s', 900.0, ParameterDescriptor(
            description='deadline of one beamforming step through the service, "busy" retries included'))
        o = PlannerOptions()      # node defaults = the library's defaults (one home)
        d('max_outer_iterations', o.max_outer_iterations, ParameterDescriptor(description='cap on Algorithm 1 iterations'))
        d('rel_gain_tol', float(o.rel_gain_tol), ParameterDescriptor(
            description='Algorithm 1 stop: relative R_ave gain below this'))
        d('abs_gain_tol', 0.0, ParameterDescriptor(
            description="Algorithm 1 stop on the absolute gain (the paper's 0.5); 0 = off"))
        d('sqp_maxiter', o.sqp_maxiter, ParameterDescriptor(description='SLSQP iterations per Algorithm 3 call'))
        d('beam_position', o.beam_position, ParameterDescriptor(
            description="slot beams designed at: slot (the slot's whole RK4 grid, gains at every point), "
                        "start (p(tau_n-1), the paper), mid or end"))
        d('gain_margin', float(o.gain_margin), ParameterDescriptor(
            description='relative sensing margin planned (trajectory and beams): Theta_r >= (1 + m) Theta_th; '
                        'acceptance still asks Theta_th (isac mission --online: 0.12)'))
        d('plan_rotor_fraction', float(o.plan_rotor_fraction), ParameterDescriptor(
            description='authority headroom: the plan keeps every rotor at xi_i^2 <= this x xi_max^2 (P2; '
                        'P1: the attack angle\'s thrust); acceptance checks the physical xi_max^2 (1: no headroom)'))
        d('plan_max_tilt_deg', float(o.plan_max_tilt_deg), ParameterDescriptor(
            description='authority headroom: the plan keeps the tilt (P2) / attack angle chi (P1) below this '
                        '[deg]; acceptance checks the physical envelope (90: no headroom)'))
        d('workers', o.beamform_workers, ParameterDescriptor(
            description='beamforming processes (in-process mode, use_beamformer_service false)'))
        d('replan', 'off', ParameterDescriptor(
            description='off (the paper: fly the plan) or receding (replan from the measured state every '
                        'replan_every_slots slot boundaries; P1/P2)', read_only=True))
        for name, default, text in ReplanSettings.parameters():     # replan_*: one home, replan_session
            d(name, default, ParameterDescriptor(description=text, read_only=True))
        for name, default, text in RescueSettings.parameters():     # rescue_*: one home, rescue
            d(name, default, ParameterDescriptor(description=text, read_only=True))
        d('plan_with_reports', True, ParameterDescriptor(
            description='replan receding: windows and remainders for the users predicted from their reports on '
                        'isac/users, a remainder re-plan when one leaves or rejoins; false: the scenario\'s users',
            read_only=True))
        # the beamformer's names and defaults (one home: isac_common.user_prediction)
        d('user_accel_psd', DEFAULT_ACCEL_PSD, ParameterDescriptor(
            description='planned users: white-acceleration spectral density q [m^2/s^3] per axis of the users\' '
                        'constant-velocity Kalman filters (isac_common.user_prediction), as the beamformer\'s',
            read_only=True))
        d('user_initial_speed_std', DEFAULT_INITIAL_SPEED_STD, ParameterDescriptor(
            description='planned users: prior std [m/s] of each velocity component of a new user track',
            read_only=True))
        ob = OBSERVER_DEFAULTS
        d('observer_publish_every', 10, ParameterDescriptor(
            description='publish the disturbance estimate every n-th odometry sample (0: never)', read_only=True))
        d('observer_force_rate_std_n', ob.force_rate_std_n, ParameterDescriptor(
            description='disturbance observer: random-walk intensity of the force [N/sqrt(s)]', read_only=True))
        d('observer_velocity_std_mps', ob.velocity_std_mps, ParameterDescriptor(
            description='disturbance observer: odometry velocity noise std [m/s]', read_only=True))
        d('observer_accel_std_mps2', ob.accel_std_mps2, ParameterDescriptor(
            description="disturbance observer: white model error of the vehicle's own acceleration [m/s^2]",
            read_only=True))
        d('plan_cache_dir', '', ParameterDescriptor(
            description="a plan cache (isac_planner.plan_cache): an accepted plan for the same key is read "
                        "back instead of planned; '' off", read_only=True))
        d('plan_cache_key', '', ParameterDescriptor(
            description='the key of this plan (the mission computes it from the scenario, the planner and '
                        "beamformer parameters and the planning code); '' off", read_only=True))
        d('task_check_budget_s', 1.0, ParameterDescriptor(
            description='sensing-task requests: wall seconds of solver time the plan check may spend (the '
                        'answer is due within 2 s; slots left unverified are named in the answer)', read_only=True))
        pv = lambda name: self.get_parameter(name).value  # noqa: E731
        try:
            self.limits = declare_limits(self)
            self.scenario = load_scenario(pv('scenario'), limits=self.limits)
            self.replan_mode = str(pv('replan'))
            settings = ReplanSettings.from_params(pv)
            check_planner_config(pv('scheme'), self.replan_mode, settings)
            rescue = RescueSettings.from_params(pv)
            self.options().envelope(self.scenario.vehicle_params())      # bad headroom: refused at start
            observer = ObserverSettings(force_rate_std_n=float(pv('observer_force_rate_std_n')),
                                        velocity_std_mps=float(pv('observer_velocity_std_mps')),
                                        accel_std_mps2=float(pv('observer_accel_std_mps2')))
            self.observer_every = int(pv('observer_publish_every'))
            if self.observer_every < 0:
                raise ValueError('observer_publish_every must be >= 0')
            users = (UserPredictor(self.scenario.num_users, accel_psd=float(pv('user_accel_psd')),
                                   initial_speed_std=float(pv('user_initial_speed_std')))
                     if bool(pv('plan_with_reports')) else None)
        except (InputError, ValueError) as exc:
            raise SystemExit(f'planner: {exc}')
        self.group = ReentrantCallbackGroup()
        pub = lambda typ, name: self.create_publisher(typ, name, qos_for(name))  # noqa: E731
        self.status_pub, self.scenario_pub = pub(PlannerStatus, topics.PLANNER_STATUS), pub(ScenarioMsg, topics.SCENARIO)
        self.profile_pub = pub(ControlProfile, topics.PLAN_CONTROL_PROFILE)
        self.waypoints_pub, self.path_pub = pub(Waypoints, topics.PLAN_WAYPOINTS), pub(Path, topics.PLAN_PATH)
        self.schedule_pub = pub(BeamformingSchedule, topics.PLAN_BEAMFORMING)
        self.client = self.beamformer_client()
        self.reply_path_checked = False      # check_reply_path: the first reply reached us
        self.create_service(Trigger, '~/plan', self.on_plan_request, callback_group=self.group)
        self.replan = ReplanSession(self.scenario, settings, self.options, observer, rescue, users)
        self.estimate_pub = pub(DisturbanceEstimate, topics.DISTURBANCE_ESTIMATE)
        self.drops = validation.DropLog(self.get_logger(), self.get_namespace())  # bad: logged once a topic
        # PlannerStatus headers on sim time (docs/CONTRACTS.md): the latest /clock; before the plant's
        # clock starts, the clock's start (sim time SIM_TIME_OFFSET_S = plan time 0: planning precedes t = 0)
        from builtin_interfaces.msg import Time
        from rosgraph_msgs.msg import Clock
        from isac_common.simtime import stamp_ns
        start = stamp_ns(0.0)
        self.sim_stamp = Time(sec=start // 1_000_000_000, nanosec=start % 1_000_000_000)
        self.create_subscription(Clock, topics.CLOCK, self.on_clock, qos_for(topics.CLOCK))
        self.replan_thread: Optional[threading.Thread] = None
        # odometry + applied control: the disturbance observer (always) and the replan session
        from nav_msgs.msg import Odometry
        # one at a time (the observer's samples in order); the newest sample, not a backlog (LATEST_QOS)
        flight = MutuallyExclusiveCallbackGroup()
        self.create_subscription(Odometry, topics.ODOMETRY, self.on_odometry, LATEST_QOS, callback_group=flight)
        self.create_subscription(ControlInput, topics.CONTROL, self.on_control, LATEST_QOS, callback_group=flight)
        if users is not None:   # the users as the UAV hears them (never the ground truth isac/world/users)
            self.create_subscription(UserReports, topics.USER_REPORTS, self.on_user_reports,
                                     qos_for(topics.USER_REPORTS), callback_group=flight)
        # The planning run in progress (None: idle).  It ends when the run publishes its last
        # status, not when its thread ends: a client that sees 'failed' or 'done' and asks again at
        # once is not told 'already planning'.  Only the run itself clears it (end_planning).
        self.worker: Optional[threading.Thread] = None
        self._planning_lock = threading.Lock()
        self.stop_event = threading.Event()
        self.result = None
        self.run_started = time.monotonic()   # of the planning run in progress (status elapsed_s)
        msg = scenario_to_msg(self.scenario)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.scenario_pub.publish(msg)
        # sensing tasks: the book, the latched set (task 0 from the start), the two services
        self.task_book = TaskBook(self.scenario, self.limits, float(pv('task_check_budget_s')))
        self.plan_path: Optional[tuple] = None          # (t, positions) of the plan in force (publish_plan)
        self.last_fix = (0.0, np.asarray(self.scenario.start, float))   # (plan time, xy) of the newest odometry
        self.tasks_pub = pub(SensingTasks, topics.SENSING_TASKS)
        self.publish_tasks()
        task_group = MutuallyExclusiveCallbackGroup()
        self.create_service(AddSensingTask, topics.ADD_SENSING_TASK, self.on_add_task, callback_group=task_group)
        self.create_service(RemoveSensingTask, topics.REMOVE_SENSING_TASK, self.on_remove_task,
                            callback_group=task_group)
        self.get_logger().info(f'planner ready: scenario {self.scenario.name}, scheme {pv("scheme")}')
        if pv('autostart'):
            self.start_planning()

    def on_shutdown(self) -> None:
        self.stop_event.set()   # a waiting beamformer call gives up
        self.replan.wake()

    def on_clock(self, msg: Any) -> None:
        self.sim_stamp = msg.clock   # one reference assignment: the worker threads read it as it is

    # -- receding-horizon replanning (replan_session) -------------------------------------------
    def on_odometry(self, msg: Any) -> None:
        from isac_common.simtime import plan_time
        if self.drops.admit(topics.ODOMETRY, validation.odometry_state, msg) is validation.DROPPED:
            return
        before = self.replan.observer.samples
        p = msg.pose.pose.position
        self.last_fix = (plan_time(msg.header.stamp), np.array([p.x, p.y]))   # one reference assignment
        self.replan.observe(msg, plan_time(msg.header.stamp))
        n = self.replan.observer.samples
        if self.observer_every and n != before and n % self.observer_every == 0:
            est = self.replan.force_estimate()
            if est is not None:
                self.estimate_pub.publish(disturbance_estimate_msg(est, msg.header.stamp))

    def on_control(self, msg: Any) -> None:
        u = self.drops.admit(topics.CONTROL, validation.applied_control, msg)
        if u is not validation.DROPPED:
            # the rotors' xi_i^2 tell the rescue trigger a clamped rotor (rescue.control_saturated)
            self.replan.observe_control(u, list(getattr(msg, 'rotor_speeds_squared', ())))

    def on_user_reports(self, msg: Any) -> None:
        """Held by the session until a replan's measurement reaches their receipt stamp (sim time)."""
        reports = self.drops.admit(topics.USER_REPORTS, validation.user_reports, msg, self.scenario.num_users,
                                   self.limits)
        if reports is validation.DROPPED or not reports:
            return
        self.replan.hold_reports(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec, reports)

    def start_replanning(self, res: Any) -> None:
        self.replan.begin(res)
        self.replan_thread = threading.Thread(target=self.replan.loop, daemon=True, args=(
            self.stop_event, self.publish_plan, self.report_replan, self.get_logger().debug))
        self.replan_thread.start()
        cfg = self.replan.settings
        self.get_logger().info(f'receding-horizon replanning on: every {cfg.every_slots} slot(s), window '
                               f'{cfg.horizon_slots} slots')

    def report_replan(self, r: ReplanReport) -> None:
        self.status_pub.publish(replan_status_msg(str(self.get_parameter('scheme').value), r.revision, r.first_slot,
                                                  r.latency_s, r.outcome, r.counts, r.message,
                                                  self.sim_stamp, r.kind, r.trigger_slot))
        # two call sites: rclpy fixes a call site's severity on its first call (a second severity from
        # the same line raises "Logger severity cannot be changed between calls", which killed the
        # replan thread at its first non-adopted replan)
        if r.outcome in ('adopted', 'triggered', 'requested'):
            self.get_logger().info(r.text)
        else:
            self.get_logger().warning(r.text)

    # -- control ----------------------------------------------------------------------
    def on_plan_request(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if self.start_planning():
            resp.success, resp.message = True, f'planning {self.get_parameter("scheme").value} started'
        else:
            resp.success, resp.message = False, 'already planning'
        return resp

    def start_planning(self) -> bool:
        with self._planning_lock:
            if self.worker is not None:
                return False
            self.worker = worker = threading.Thread(target=self.run, daemon=True)
        worker.start()
        return True

    def end_planning(self, progress: Any = None) -> None:
        """The calling run no longer counts as planning; then publish its last status (if any)."""
        with self._planning_lock:
            if self.worker is threading.current_thread():
                self.worker = None
        if progress is not None:
            self.publish_progress(progress)

    def options(self) -> PlannerOptions:
        return PlannerOptions.from_params(lambda name: self.get_parameter(name).value)

    def publish_progress(self, p: Any) -> None:
        self.status_pub.publish(status_msg(as_published(p), self.sim_stamp))
        line = progress_line(p)
        if line is not None:
            self.get_logger().info(line)

    def fail(self, scheme: str, message: str, t0: float) -> None:
        self.get_logger().error(f'planning failed: {message}')
        self.end_planning(failed_progress(scheme, message, time.monotonic() - t0))

    def publish_plan(self, res: Any) -> None:
        """The latched plan topics of a plan or revision, one stamp (the plant pairs them by it)."""
        stamp = self.get_clock().now().to_msg()
        self.profile_pub.publish(control_profile_msg(res, self.scenario, stamp))
        self.waypoints_pub.publish(waypoints_msg(res, self.scenario, stamp))
        self.path_pub.publish(path_msg(res, self.scenario, stamp))
        self.schedule_pub.publish(schedule_msg(res, self.scenario, stamp))
        # the plan in force's positions for the sensing-task check: a revision replaces its remainder
        t, p = np.asarray(res.trajectory.t, float), np.asarray(res.trajectory.position, float)[:, :2]
        old = self.plan_path
        if int(getattr(res, 'revision', 0)) > 0 and old is not None:
            keep = old[0] < t[0] - 1e-9
            t, p = np.concatenate([old[0][keep], t]), np.concatenate([old[1][keep], p])
        self.plan_path = (t, p)

    # -- sensing tasks ------------------------------------------------------------------
    def publish_tasks(self) -> None:
        self.tasks_pub.publish(sensing_tasks_to_msg(self.task_book.tasks(), self.sim_stamp))

    def now_plan_s(self) -> float:
        from isac_common.simtime import plan_time
        return max(plan_time(self.sim_stamp), 0.0)

    def on_add_task(self, req: AddSensingTask.Request, resp: AddSensingTask.Response) -> AddSensingTask.Response:
        t0 = time.monotonic()
        try:
            now = self.now_plan_s()
            t_fix, xy = self.last_fix
            pos_now = xy if t_fix >= now - self.scenario.slot_duration_s else np.asarray(self.scenario.start, float)
            pts = req.points
            if len(pts) > self.limits.max_targets:       # before converting a huge list
                ok, why, task, first = False, f'{len(pts)} points, over the limit max_targets = {self.limits.max_targets}', None, 0
            else:
                ok, why, task, first = self.task_book.add(
                    int(req.task_id), (req.center.x, req.center.y), float(req.size_x_m), float(req.size_y_m),
                    float(req.grid_spacing_m), [(p.x, p.y) for p in pts], float(req.gain_threshold_dbm),
                    float(req.start_s), float(req.end_s), now_s=now, position_now=pos_now, plan_path=self.plan_path)
        except Exception as exc:  # noqa: BLE001 - a bad request is answered, never a crash
            self.get_logger().debug(traceback.format_exc())
            ok, why, task, first = False, f'request not understood: {type(exc).__name__}: {exc}', None, 0
        resp.accepted, resp.reason, resp.first_slot = ok, why.replace('\n', ' '), int(first)
        if task is not None:
            from isac_beamformer.conversions import sensing_task_to_msg
            resp.task = sensing_task_to_msg(task)
            self.publish_tasks()
        latency = time.monotonic() - t0
        self.status_pub.publish(task_status_msg(str(self.get_parameter('scheme').value), int(req.task_id),
                                                'accepted' if ok else 'refused', first, latency, resp.reason,
                                                self.sim_stamp))
        line = f'sensing task {int(req.task_id)} {"accepted" if ok else "refused"} in {latency:.3f} s: {resp.reason}'
        # two call sites: rclpy fixes a call site's severity on its first call (see report_replan)
        if ok:
            self.get_logger().info(line)
        else:
            self.get_logger().warning(line)
        return resp

    def on_remove_task(self, req: RemoveSensingTask.Request,
                       resp: RemoveSensingTask.Response) -> RemoveSensingTask.Response:
        ok, why, first = self.task_book.remove(int(req.task_id), self.now_plan_s())
        resp.removed, resp.reason, resp.first_slot = ok, why, int(first)
        if ok:
            self.publish_tasks()
        self.status_pub.publish(task_status_msg(str(self.get_parameter('scheme').value), int(req.task_id),
                                                'removed' if ok else 'not_removed', first, 0.0, why, self.sim_stamp))
        self.get_logger().info(f'sensing task {int(req.task_id)}: {why}')
        return resp

    # -- beamforming through the service ------------------------------------------------
    def beamform_via_service(self, positions: np.ndarray, warm_starts: Any = None) -> list:
        if not self.client.service_is_ready():
            timeout = float(self.get_parameter('service_timeout_s').value)
            self.get_logger().info(f'waiting up to {timeout:.0f} s for /isac_beamformer/solve')
            if not self.client.wait_for_service(timeout_sec=timeout):
                raise BeamformerUnavailable(
                    f'beamformer service /isac_beamformer/solve not available within {timeout:.0f} s')
        if not self.reply_path_checked:
            self.check_reply_path()
        users = planning_users(self.scenario)    # users that move (the scenario's tracks), else None
        if users is not None and len(users) != len(positions):
            users = None
        request = solve_request(positions, warm_starts, self.scenario, self.options().gain_margin, slot_users=users)
        timeout = float(self.get_parameter('call_timeout_s').value)
        first = time.monotonic()
        deadline = first + timeout
        delays = backoff_delays()
        retries, busy = 0, ''
        while True:
            try:
                resp = self.call_once(request, deadline)
            except BeamformerUnavailable as exc:   # the deadline passed during a retry: say why it was one
                raise BeamformerUnavailable(f'{exc} after {retries} busy retries (last: {busy})' if busy
                                            else str(exc)) from None
            if not is_busy(resp.message):
                break
            busy = resp.message
            delay = next(delays)
            waited = time.monotonic() - first
            if time.monotonic() + delay > deadline:
                raise BeamformerUnavailable(
                    f'beamformer busy: gave up after {retries} retries in {waited:.0f} s (call_timeout_s = '
                    f'{timeout:g}): {resp.message}')
            retries += 1
            text = f'beamformer busy: retry {retries} in {delay:g} s ({waited:.0f} s of call_timeout_s = {timeout:g}): {resp.message}'
            self.publish_progress(retry_progress(str(self.get_parameter('scheme').value), text,
                                                 time.monotonic() - self.run_started))
            if self.stop_event.wait(delay):
                raise BeamformerUnavailable('shutting down')
        try:   # the answer comes from the graph: validated before the planner computes with it
            return slots_from_response(resp, len(positions), self.scenario, self.limits)
        except InputError as exc:
            raise BeamformerUnavailable(f'beamformer answer refused: {exc}') from None

    def beamformer_client(self) -> Any:
        return self.create_client(SolveBeamforming, topics.SOLVE_BEAMFORMING, callback_group=self.group)

    def check_reply_path(self) -> None:
        """Before the first real request: an empty probe request, re-sent until its answer arrives.

        A client sees the service "ready" once its own readers and writers matched the server's; the
        server's reply writer can match the client's reply reader later (discovery is not
        symmetric), and a reply sent before then is lost: measured in a loaded hostile-message
        mission, the planner's first request (sent the instant the service became ready) was solved
        and answered, and the planner waited for its 900 s call timeout.  The probe has no positions:
        the server refuses it at once, before its queue (no solve, no queue place), and that answer
        proves the reply path matched both ways."""
        from isac_msgs.srv import SolveBeamforming as Srv
        probe = Srv.Request()
        deadline = time.monotonic() + float(self.get_parameter('call_timeout_s').value)
        for attempt in range(1, 1000):
            try:
                self.call_once(probe, min(deadline, time.monotonic() + REPLY_PROBE_PATIENCE_S))
                break
            except BeamformerUnavailable:
                if self.stop_event.is_set() or time.monotonic() > deadline:
                    raise
                # a reply path that stays dead (seen after killed processes left shared-memory
                # transport segments behind: every reply of the server lost, for minutes) heals
                # with new endpoints: the client is made again before the next probe
                self.get_logger().warning(f'beamformer probe {attempt} unanswered within {REPLY_PROBE_PATIENCE_S:g} s: '
                                          'client re-created, probe re-sent')
                self.destroy_client(self.client)
                self.client = self.beamformer_client()
                self.client.wait_for_service(timeout_sec=float(self.get_parameter('service_timeout_s').value))
        self.reply_path_checked = True

    def call_once(self, request: Any, deadline: float) -> Any:
        """One call of the service, waited for until ``deadline`` (monotonic) or shutdown."""
        done = threading.Event()
        future = self.client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        while not done.wait(0.5):
            if self.stop_event.is_set() or time.monotonic() > deadline:
                self.client.remove_pending_request(future)
                raise BeamformerUnavailable('shutting down' if self.stop_event.is_set() else
                                            'beamformer call timed out (call_timeout_s)')
        resp = future.result()
        if resp is None:
            raise BeamformerUnavailable('beamformer call failed (no response)')
        return resp

    # -- planning -----------------------------------------------------------------------
    def run(self) -> None:
        try:
            self._run()
        finally:
            self.end_planning()      # also after an unexpected error (a no-op once the run ended)

    def _run(self) -> None:
        from isac_planner.planner import plan
        scheme = self.get_parameter('scheme').value
        t0 = self.run_started = time.monotonic()
        beamform = self.beamform_via_service if self.get_parameter('use_beamformer_service').value else None
        cache_dir, key = self.get_parameter('plan_cache_dir').value, self.get_parameter('plan_cache_key').value
        cached = plan_cache.load(pathlib.Path(cache_dir), key) if cache_dir and key else None
        try:
            if cached is not None:
                self.get_logger().info(f'plan {scheme} read from the plan cache ({key[:12]} in {cache_dir})')
                res = cached
            else:
                res = plan(self.scenario, scheme, self.options(), beamform=beamform,
                           on_progress=self.publish_progress)
                if cache_dir and key and plan_cache.store(pathlib.Path(cache_dir), key, res) is not None:
                    self.get_logger().info(f'plan {scheme} stored in the plan cache ({key[:12]})')
        except BeamformerUnavailable as exc:
            self.fail(scheme, str(exc), t0)
            return
        except Exception as exc:  # report as a status, not a traceback on the console
            self.get_logger().debug(traceback.format_exc())
            self.fail(scheme, f'{type(exc).__name__}: {exc}', t0)
            return
        self.result = res
        if res.status == 4:
            self.fail(scheme, res.message, t0)
            return
        self.publish_plan(res)
        if not res.success:
            # published for inspection (and for `isac mission --fly-infeasible`), never called done
            self.get_logger().error(f'plan {scheme} fails its acceptance test: {res.message}')
            self.end_planning(final_progress(res, scheme, time.monotonic() - t0))
            return
        done = final_progress(res, scheme, time.monotonic() - t0)
        if cached is not None:
            done = dataclasses.replace(done, message=done.message + f' (from the plan cache, key {key[:12]})')
        self.end_planning(done)
        self.get_logger().info(f'plan {scheme} published: R_ave {res.avg_rate:.4f} bits/s/Hz after '
                               f'{res.nit} outer iterations in {time.monotonic() - t0:.1f} s '
                               f'(status {res.status}: {res.message})')
        if self.replan_mode == 'receding':
            self.start_replanning(res)


# patience of one reply-path probe [s]: the server refuses an empty request at once, so only a
# lost reply waits this long
REPLY_PROBE_PATIENCE_S = 10.0


def main(args: Optional[list[str]] = None) -> None:
    run_node(PlannerNode, threads=4, args=args)   # the fourth: sensing-task answers (their own group)


if __name__ == '__main__':
    main()
