"""The planner node: runs Algorithm 1 for the configured scheme (P0 / P1 / P2) on start and
on ``~/plan`` (std_srvs/Trigger), asking the beamformer service for the per-slot beams.

Planning runs in a worker thread; the beamformer is called with ``call_async`` and the
worker waits on the future, so the executor keeps spinning (no deadlock) and status
messages flow while the solver works. Progress on ``/isac/planner/status`` at every outer
and inner iteration; at the end the latched plan: ``/isac/plan/control_profile`` first,
then ``/isac/plan/waypoints`` (same header stamp: the plant pairs them),
``/isac/plan/path`` and ``/isac/plan/beamforming``.

Receding-horizon replanning (``replan: receding``, P1/P2; :mod:`isac_planner.receding`): once the
plan is published, every ``replan_every_slots`` slot boundaries tau_s entered by the vehicle (seen
on ``/uav/odometry``), a replan thread takes the latest odometry, predicts the state at the next
boundary tau_{s+1} (``replan_prediction``: the plan in force there plus the present tracking
error, or the model rolled out from the measurement), solves the window of
``replan_horizon_slots`` slots (warm start: the plan in force shifted) and publishes the result
as the next plan revision (first_slot s + 1) on the latched plan topics -- only if the vehicle's
plan time (latest odometry stamp) is still ``replan_deadline_margin_s`` before tau_{s+1}.  A late
replan is dropped (the plan in force stays) and counted, as is a failed one; each replan's
latency and outcome is a PlannerStatus (phase ``replanning``).  The replan thread never blocks
the executor.
"""
from __future__ import annotations

import math
import threading
import time
import traceback
from typing import Any, Optional

import numpy as np
from nav_msgs.msg import Path
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from std_srvs.srv import Trigger

from isac_beamformer.conversions import scenario_to_msg, slot_result_from_msg, slot_to_msg, point
from isac_common import topics
from isac_common.qos import qos_for
from isac_common import validation
from isac_common.errors import InputError
from isac_common.limits import declare_limits
from isac_common.scenario import load_scenario
from isac_msgs.msg import (BeamformingSchedule, ControlProfile, PlannerStatus, Scenario as ScenarioMsg,
                           Waypoints)
from isac_msgs.srv import SolveBeamforming
from isac_common.node_runtime import run_node
from isac_planner.conversions import (control_profile_msg, path_msg, replan_status_msg, schedule_msg,
                                      status_msg, waypoints_msg)
from isac_planner.options import PlannerOptions



class BeamformerUnavailable(RuntimeError):
    pass


class PlannerNode(Node):
    def __init__(self) -> None:
        super().__init__('planner')
        d = self.declare_parameter
        d('scenario', 'paper', ParameterDescriptor(description='scenario name or YAML path', read_only=True))
        d('scheme', 'P2', ParameterDescriptor(description='P0 (model-free [15]), P1 (3-DoF), P2 (6-DoF)'))
        d('autostart', True, ParameterDescriptor(description='plan once on start'))
        d('use_beamformer_service', True, ParameterDescriptor(
            description='beams from /isac_beamformer/solve (else the library in-process)'))
        d('service_timeout_s', 60.0, ParameterDescriptor(
            description='wait this long for the beamformer service before failing'))
        d('call_timeout_s', 900.0, ParameterDescriptor(description='timeout of one solve call'))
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
        d('workers', o.beamform_workers, ParameterDescriptor(
            description='beamforming processes (in-process mode, use_beamformer_service false)'))
        d('replan', 'off', ParameterDescriptor(
            description='off (the paper: fly the plan) or receding (replan from the measured state every '
                        'replan_every_slots slot boundaries; P1/P2)', read_only=True))
        d('replan_every_slots', 1, ParameterDescriptor(description='replan every K-th slot boundary',
                                                       read_only=True))
        d('replan_horizon_slots', 10, ParameterDescriptor(description='window length H of a replan [slots]',
                                                          read_only=True))
        d('replan_min_window_slots', 3, ParameterDescriptor(
            description='no replan once fewer slots than this remain after the boundary (a short last window '
                        'ends in a dash the tracker lags behind)', read_only=True))
        d('replan_prediction', 'tracking', ParameterDescriptor(
            description='state at the next boundary: tracking (the plan in force there plus the present tracking '
                        'error) or model (the model rolled out from the measurement, no feedback)', read_only=True))
        d('replan_sqp_maxiter', 10, ParameterDescriptor(
            description='SLSQP iterations of one replan (one Algorithm 3 solve; polish only if infeasible)',
            read_only=True))
        d('replan_deadline_margin_s', 0.05, ParameterDescriptor(
            description='a replan is published only if the vehicle is at least this long (plan time) before '
                        'the boundary it is for; else dropped and counted late', read_only=True))
        d('replan_extra_delay_s', 0.0, ParameterDescriptor(
            description='TEST PARAMETER: wall seconds added to every replan before its deadline check '
                        '(forces late replans); 0 in missions', read_only=True))
        d('replan_delay_attempt', 0, ParameterDescriptor(
            description='TEST PARAMETER: apply replan_extra_delay_s only to the n-th replan attempt (1-based; '
                        '0: to every replan)', read_only=True))
        try:
            self.limits = declare_limits(self)
            self.scenario = load_scenario(self.get_parameter('scenario').value, limits=self.limits)
        except InputError as exc:
            raise SystemExit(f'planner: {exc}')
        scheme = self.get_parameter('scheme').value
        if scheme not in ('P0', 'P1', 'P2'):
            raise SystemExit(f"planner: scheme must be P0, P1 or P2, not {scheme!r}")
        self.group = ReentrantCallbackGroup()
        self.status_pub = self.create_publisher(PlannerStatus, topics.PLANNER_STATUS, qos_for(topics.PLANNER_STATUS))
        self.scenario_pub = self.create_publisher(ScenarioMsg, topics.SCENARIO, qos_for(topics.SCENARIO))
        self.profile_pub = self.create_publisher(ControlProfile, topics.PLAN_CONTROL_PROFILE, qos_for(topics.PLAN_CONTROL_PROFILE))
        self.waypoints_pub = self.create_publisher(Waypoints, topics.PLAN_WAYPOINTS, qos_for(topics.PLAN_WAYPOINTS))
        self.path_pub = self.create_publisher(Path, topics.PLAN_PATH, qos_for(topics.PLAN_PATH))
        self.schedule_pub = self.create_publisher(BeamformingSchedule, topics.PLAN_BEAMFORMING, qos_for(topics.PLAN_BEAMFORMING))
        self.client = self.create_client(SolveBeamforming, topics.SOLVE_BEAMFORMING, callback_group=self.group)
        self.create_service(Trigger, '~/plan', self.on_plan_request, callback_group=self.group)
        self.replan_mode = str(self.get_parameter('replan').value)
        if self.replan_mode not in ('off', 'receding'):
            raise SystemExit(f"planner: replan must be 'off' or 'receding', not {self.replan_mode!r}")
        if self.get_parameter('replan_prediction').value not in ('tracking', 'model'):
            raise SystemExit("planner: replan_prediction must be 'tracking' or 'model'")
        if self.replan_mode == 'receding' and scheme == 'P0':
            raise SystemExit('planner: replan receding needs a dynamic scheme (P1 or P2), not P0')
        for name in ('replan_every_slots', 'replan_horizon_slots', 'replan_sqp_maxiter', 'replan_min_window_slots'):
            if int(self.get_parameter(name).value) < 1:
                raise SystemExit(f'planner: {name} must be >= 1')
        self.replan_lock = threading.Condition()
        self.odom: Any = None                 # latest odometry (message, plan time)
        self.odom_slot = -1                   # slot of the latest odometry sample
        self.counts = dict(adopted=0, late=0, failed=0)
        self.attempts = 0                     # replans started
        self.plan_in_force: Any = None
        self.replan_thread: Optional[threading.Thread] = None
        if self.replan_mode == 'receding':
            from nav_msgs.msg import Odometry
            from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
            self.create_subscription(Odometry, topics.ODOMETRY, self.on_odometry, qos_for(topics.ODOMETRY),
                                     callback_group=MutuallyExclusiveCallbackGroup())
        self.worker: Optional[threading.Thread] = None
        self.stop_event = threading.Event()
        self.result = None
        msg = scenario_to_msg(self.scenario)
        msg.header.stamp = self.get_clock().now().to_msg()
        self.scenario_pub.publish(msg)
        self.get_logger().info(f'planner ready: scenario {self.scenario.name}, scheme {scheme}')
        if self.get_parameter('autostart').value:
            self.start_planning()

    def on_shutdown(self) -> None:
        self.stop_event.set()   # a waiting beamformer call gives up
        with self.replan_lock:
            self.replan_lock.notify_all()

    # -- receding-horizon replanning ----------------------------------------------------------
    def on_odometry(self, msg: Any) -> None:
        from isac_common.simtime import plan_time, slot_of
        try:
            validation.odometry_position(msg)
        except InputError as exc:
            if not hasattr(self, 'drops'):
                self.drops = validation.DropLog(self.get_logger())
            self.drops.drop(topics.ODOMETRY, exc)
            return
        t = plan_time(msg.header.stamp)
        if t < -1e-9:
            return
        scn = self.scenario
        with self.replan_lock:
            if self.odom is not None and t < self.odom[1]:
                return
            self.odom = (msg, t)
            s = slot_of(t, scn.slot_duration_s, scn.num_slots) if t < scn.horizon_s - 1e-9 else scn.num_slots
            if s > self.odom_slot:
                self.odom_slot = s
                self.replan_lock.notify_all()

    def start_replanning(self, res: Any) -> None:
        from isac_planner.receding import initial_plan_in_force
        from isac_planner.planner import make_model
        from isac_planner.algorithm1 import steps_per_slot
        self.plan_in_force = initial_plan_in_force(res)
        self.model, _ = make_model(self.scenario, res.scheme)
        self.K = steps_per_slot(self.scenario)
        self.nominal = self.plan_in_force.boundary_states(self.model, self.scenario.slot_duration_s, self.K)
        self.replan_thread = threading.Thread(target=self.replan_loop, daemon=True)
        self.replan_thread.start()
        self.get_logger().info('receding-horizon replanning on: every '
                               f'{self.get_parameter("replan_every_slots").value} slot(s), window '
                               f'{self.get_parameter("replan_horizon_slots").value} slots')

    def replan_loop(self) -> None:
        scn = self.scenario
        every = int(self.get_parameter('replan_every_slots').value)
        done = -1
        while not self.stop_event.is_set():
            with self.replan_lock:
                while not self.stop_event.is_set() and self.odom_slot <= done:
                    self.replan_lock.wait(0.5)
                if self.stop_event.is_set():
                    return
                s, (odom, t_meas) = self.odom_slot, self.odom
            done = s
            if scn.num_slots - (s + 1) < int(self.get_parameter('replan_min_window_slots').value):
                return                                   # too little of the mission left to replan
            if s % every != 0:
                continue
            try:
                self.replan_once(s + 1, odom, t_meas)
            except Exception as exc:  # a replan error is a failed replan, never a dead thread
                self.get_logger().debug(traceback.format_exc())
                self.report_replan(s + 1, 0.0, 'failed', f'{type(exc).__name__}: {exc}')

    def measured_state(self, odom: Any) -> np.ndarray:
        from uav_dynamics_sim.predict import quaternion_to_euler, state_from_measurement
        p, o, tw = odom.pose.pose.position, odom.pose.pose.orientation, odom.twist.twist
        return state_from_measurement(self.model.nx, [p.x, p.y], [tw.linear.x, tw.linear.y],
                                      quaternion_to_euler(o.x, o.y, o.z, o.w),
                                      [tw.angular.x, tw.angular.y, tw.angular.z])

    def current_plan_time(self) -> float:
        with self.replan_lock:
            return self.odom[1] if self.odom is not None else -math.inf

    def replan_once(self, first: int, odom: Any, t_meas: float) -> None:
        """One replan for the boundary tau_first (module docstring); publishes or drops it."""
        from isac_planner.receding import predict_state, predict_tracking, replan_window, revision_result
        t0 = time.monotonic()
        self.attempts += 1
        attempt = self.attempts
        scn = self.scenario
        Ts = scn.slot_duration_s
        pif = self.plan_in_force
        tau = first * Ts
        x_meas = self.measured_state(odom)
        if self.get_parameter('replan_prediction').value == 'model':
            x_pred = predict_state(self.model, x_meas, pif.slot_controls(first - 1), tau - t_meas,
                                   float(scn.vehicle_params().integration_step_s))
        else:
            x_pred = predict_tracking(self.model, pif, x_meas, t_meas, tau, Ts, self.K)
        from isac_planner.receding import window_options
        opts = window_options(self.options(), int(self.get_parameter('replan_sqp_maxiter').value))
        res = replan_window(scn, self.model, pif, self.nominal, x_pred, first,
                            int(self.get_parameter('replan_horizon_slots').value), opts)
        extra = float(self.get_parameter('replan_extra_delay_s').value)
        only = int(self.get_parameter('replan_delay_attempt').value)
        if extra > 0 and only in (0, attempt):
            self.stop_event.wait(extra)
        latency = time.monotonic() - t0
        if not res.success:
            self.report_replan(first, latency, 'failed', res.message)
            return
        margin = float(self.get_parameter('replan_deadline_margin_s').value)
        now = self.current_plan_time()
        if now + margin > tau:
            self.report_replan(first, latency, 'late', f'missed the boundary of slot {first} (t = {tau:.3f} s): '
                               f'vehicle at t = {now:.3f} s, margin {margin:.3f} s; the plan in force stays')
            return
        new = res.plan
        rec = revision_result(new, self.model, scn)
        stamp = self.get_clock().now().to_msg()
        self.profile_pub.publish(control_profile_msg(rec, scn, stamp))
        self.waypoints_pub.publish(waypoints_msg(rec, scn, stamp))
        self.path_pub.publish(path_msg(rec, scn, stamp))
        self.schedule_pub.publish(schedule_msg(rec, scn, stamp))
        self.plan_in_force = new
        self.report_replan(first, latency, 'adopted', f'revision {new.revision} from slot {first}: R_ave(window) '
                           f'{res.avg_rate:.4f}, terminal error {res.terminal_error_m:.3f} m ({res.terminal}), '
                           f'{res.nit} SQP iterations')

    def report_replan(self, first: int, latency: float, outcome: str, message: str) -> None:
        self.counts[outcome] += 1
        rev = self.plan_in_force.revision if self.plan_in_force is not None else 0
        scheme = str(self.get_parameter('scheme').value)
        self.status_pub.publish(replan_status_msg(scheme, rev, first, latency, outcome, self.counts, message,
                                                  self.get_clock().now().to_msg()))
        text = f'replan for slot {first}: {outcome} after {latency:.3f} s ({message})'
        if outcome == 'adopted':
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    # -- control ----------------------------------------------------------------------
    def on_plan_request(self, req: Trigger.Request, resp: Trigger.Response) -> Trigger.Response:
        if self.worker is not None and self.worker.is_alive():
            resp.success, resp.message = False, 'already planning'
        else:
            self.start_planning()
            resp.success, resp.message = True, f'planning {self.get_parameter("scheme").value} started'
        return resp

    def start_planning(self) -> None:
        self.worker = threading.Thread(target=self.run, daemon=True)
        self.worker.start()

    def options(self) -> Any:
        abs_tol = float(self.get_parameter('abs_gain_tol').value)
        return PlannerOptions(max_outer_iterations=int(self.get_parameter('max_outer_iterations').value),
                              rel_gain_tol=float(self.get_parameter('rel_gain_tol').value),
                              abs_gain_tol=abs_tol if abs_tol > 0 else None,
                              sqp_maxiter=int(self.get_parameter('sqp_maxiter').value),
                              beam_position=str(self.get_parameter('beam_position').value),
                              beamform_workers=int(self.get_parameter('workers').value))

    def publish_progress(self, p: Any) -> None:
        if p.phase == 'done' and not p.message.startswith('plan published'):
            p.phase = 'publishing'   # the node says 'done' once the plan is on the latched topics
        self.status_pub.publish(status_msg(p, self.get_clock().now().to_msg()))
        if p.phase != 'trajectory' or p.inner == 0:
            self.get_logger().info(f'[{p.scheme}] {p.phase} outer {p.outer} inner {p.inner}: '
                                   f'R_ave {p.avg_rate:.4f} mu {p.penalty:.3g} '
                                   f'violation {p.max_constraint_violation:.3g} ({p.elapsed_s:.1f} s) {p.message}')

    def fail(self, scheme: str, message: str, t0: float) -> None:
        from isac_planner.results import PlannerProgress
        self.get_logger().error(f'planning failed: {message}')
        self.publish_progress(PlannerProgress(scheme=scheme, phase='failed', outer=0, inner=0,
                                              avg_rate=float('nan'), penalty=0.0,
                                              max_constraint_violation=float('nan'),
                                              elapsed_s=time.monotonic() - t0, message=message))

    # -- beamforming through the service ------------------------------------------------
    def beamform_via_service(self, positions: np.ndarray, warm_starts: Any = None) -> list:
        if not self.client.service_is_ready():
            timeout = float(self.get_parameter('service_timeout_s').value)
            self.get_logger().info(f'waiting up to {timeout:.0f} s for /isac_beamformer/solve')
            if not self.client.wait_for_service(timeout_sec=timeout):
                raise BeamformerUnavailable(
                    f'beamformer service /isac_beamformer/solve not available within {timeout:.0f} s')
        positions = np.asarray(positions, dtype=float)
        pps = positions.shape[1] if positions.ndim == 3 else 1    # slot paths (P, K, 2) or points (P, 2)
        req = SolveBeamforming.Request(positions=[point(x, y, self.scenario.altitude)
                                                  for x, y in positions.reshape(-1, 2)],
                                       positions_per_slot=pps)
        if warm_starts is not None and any(w is not None for w in warm_starts):
            from isac_msgs.msg import SlotBeamforming
            req.warm_start = [slot_to_msg(w, i, positions[i].reshape(-1, 2)[0], self.scenario) if w is not None
                              else SlotBeamforming() for i, w in enumerate(warm_starts)]
        done = threading.Event()
        future = self.client.call_async(req)
        future.add_done_callback(lambda _f: done.set())
        timeout = float(self.get_parameter('call_timeout_s').value)
        while not done.wait(0.5):
            timeout -= 0.5
            if self.stop_event.is_set() or timeout <= 0:
                self.client.remove_pending_request(future)
                raise BeamformerUnavailable('beamformer call timed out' if timeout <= 0 else 'shutting down')
        resp = future.result()
        if resp is None:
            raise BeamformerUnavailable('beamformer call failed (no response)')
        scn = self.scenario
        try:   # the answer comes from the graph: validated before the planner computes with it
            validation.solve_response(resp, len(positions), scn.num_antennas, scn.num_users,
                                      scn.num_targets, self.limits)
        except InputError as exc:
            raise BeamformerUnavailable(f'beamformer answer refused: {exc}') from None
        return [slot_result_from_msg(s, self.scenario) for s in resp.slots]

    # -- planning -----------------------------------------------------------------------
    def run(self) -> None:
        from isac_planner.planner import plan
        scheme = self.get_parameter('scheme').value
        t0 = time.monotonic()
        beamform = self.beamform_via_service if self.get_parameter('use_beamformer_service').value else None
        try:
            res = plan(self.scenario, scheme, self.options(), beamform=beamform,
                       on_progress=self.publish_progress)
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
        stamp = self.get_clock().now().to_msg()
        self.profile_pub.publish(control_profile_msg(res, self.scenario, stamp))
        self.waypoints_pub.publish(waypoints_msg(res, self.scenario, stamp))
        self.path_pub.publish(path_msg(res, self.scenario, stamp))
        self.schedule_pub.publish(schedule_msg(res, self.scenario, stamp))
        from isac_planner.results import INFEASIBLE_PLAN_PREFIX, PlannerProgress
        c = res.constraints
        viol = max(0.0, -c.min_gain_margin_rel, c.max_speed / c.v_max - 1.0, c.terminal_error_m) if c else float('nan')
        if not res.success:
            # published for inspection (and for `isac mission --fly-infeasible`), never called done
            self.get_logger().error(f'plan {scheme} fails its acceptance test: {res.message}')
            self.publish_progress(PlannerProgress(
                scheme=scheme, phase='failed', outer=res.nit, inner=0, avg_rate=res.avg_rate, penalty=0.0,
                max_constraint_violation=viol, elapsed_s=time.monotonic() - t0, converged=False,
                message=INFEASIBLE_PLAN_PREFIX + res.message))
            return
        self.publish_progress(PlannerProgress(
            scheme=scheme, phase='done', outer=res.nit, inner=0, avg_rate=res.avg_rate, penalty=0.0,
            max_constraint_violation=viol, elapsed_s=time.monotonic() - t0, converged=res.status == 0,
            message=f'plan published: {res.message}'))
        self.get_logger().info(f'plan {scheme} published: R_ave {res.avg_rate:.4f} bits/s/Hz after '
                               f'{res.nit} outer iterations in {time.monotonic() - t0:.1f} s '
                               f'(status {res.status}: {res.message})')
        if self.replan_mode == 'receding':
            self.start_replanning(res)


def main(args: Optional[list[str]] = None) -> None:
    run_node(PlannerNode, threads=3, args=args)


if __name__ == '__main__':
    main()
