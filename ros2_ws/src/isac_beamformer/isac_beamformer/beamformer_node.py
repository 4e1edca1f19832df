"""The beamformer node: the ``/isac_beamformer/solve`` service (per-slot SCA + SDR beams at
given positions) and, in flight, the beams in force on ``/isac/beamforming``.

beam_mode ``planned`` (the paper): the beams of the latched plan ``/isac/plan/beamforming``.
beam_mode ``online`` (beyond the paper): re-solved at the measured position from
``/uav/odometry`` at each slot start, warm-started from the planned slot.
A slot's beams are published once, when the first odometry sample inside it arrives; the
plant's lock-step mode waits for them, which makes online runs machine-independent.
"""
from __future__ import annotations

import copy
import math
import time
from typing import Any

import numpy as np
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node

from isac_beamformer import slot_solver
from isac_beamformer.conversions import beams_from_msg, scenario_from_msg, slot_to_msg
from isac_common import topics
from isac_common.qos import qos_for
from isac_common.scenario import ScenarioError, load_scenario
from isac_msgs.msg import BeamformingSchedule, SlotBeamforming
from isac_msgs.srv import SolveBeamforming
from isac_common.node_runtime import run_node
from isac_common.simtime import plan_time, slot_of



def validate_request(req: Any, num_antennas: int, num_users: int) -> str:
    """Empty string if the request is well formed, else the reason."""
    n = len(req.positions)
    if n == 0:
        return 'no positions given'
    for i, p in enumerate(req.positions):
        if not (math.isfinite(p.x) and math.isfinite(p.y) and math.isfinite(p.z)):
            return f'position {i} is not finite ({p.x}, {p.y}, {p.z})'
    if req.warm_start and len(req.warm_start) != n:
        return f'warm_start has {len(req.warm_start)} entries for {n} positions (give none or one each)'
    for i, ws in enumerate(req.warm_start):
        if ws.num_antennas == 0 and not ws.w_real:
            continue  # an empty entry: no warm start for this position
        if ws.num_antennas != num_antennas or ws.num_users != num_users:
            return f'warm_start {i} is for N={ws.num_antennas}, M={ws.num_users}; scenario has N={num_antennas}, M={num_users}'
        try:
            beams_from_msg(ws)
        except ValueError as exc:
            return f'warm_start {i}: {exc}'
    for name in ('slot_start_s', 'slot_end_s'):
        values = getattr(req, name)
        if len(values) not in (0, n):
            return f'{name} has {len(values)} entries for {n} positions'
        if not all(math.isfinite(v) for v in values):
            return f'{name} is not finite'
    return ''


class BeamformerNode(Node):
    def __init__(self) -> None:
        super().__init__('isac_beamformer')
        self.declare_parameter('scenario', 'paper', ParameterDescriptor(
            description='shipped scenario name (paper, quick) or path to a scenario YAML', read_only=True))
        self.declare_parameter('beam_mode', 'planned', ParameterDescriptor(
            description='beams in force in flight: planned (the plan, as in the paper) or online '
                        '(re-solved at the measured position)'))
        self.declare_parameter('workers', 2, ParameterDescriptor(
            description='processes used for a multi-position service request'))
        self.declare_parameter('sca_tolerance', 1e-4, ParameterDescriptor(
            description='SCA stop: relative change of the true weighted sum rate'))
        self.declare_parameter('max_sca_iterations', 60, ParameterDescriptor(
            description='cap on SCA iterations per slot'))
        try:
            self.scenario = load_scenario(self.get_parameter('scenario').value)
        except (ScenarioError, OSError) as exc:
            raise SystemExit(f'isac_beamformer: {exc}')
        mode = self.get_parameter('beam_mode').value
        if mode not in ('planned', 'online'):
            raise SystemExit(f"isac_beamformer: beam_mode must be 'planned' or 'online', not {mode!r}")
        self.plan: BeamformingSchedule | None = None
        self.last_slot_published = -1
        self.service_group = MutuallyExclusiveCallbackGroup()
        self.flight_group = MutuallyExclusiveCallbackGroup()
        self.create_service(SolveBeamforming, topics.SOLVE_BEAMFORMING, self.on_solve,
                            callback_group=self.service_group)
        self.in_force_pub = self.create_publisher(SlotBeamforming, topics.BEAMFORMING, qos_for(topics.BEAMFORMING))
        self.create_subscription(BeamformingSchedule, topics.PLAN_BEAMFORMING, self.on_plan, qos_for(topics.PLAN_BEAMFORMING),
                                 callback_group=self.flight_group)
        self.create_subscription(Odometry, topics.ODOMETRY, self.on_odometry, qos_for(topics.ODOMETRY),
                                 callback_group=self.flight_group)
        self.get_logger().info(f'isac_beamformer ready: scenario {self.scenario.name}, '
                               f'N={self.scenario.num_antennas}, M={self.scenario.num_users}, '
                               f'J={self.scenario.num_targets}, beam_mode {mode}')

    def solver_options(self) -> slot_solver.SolverOptions:
        return slot_solver.SolverOptions(rel_tol=float(self.get_parameter('sca_tolerance').value),
                                         max_iterations=int(self.get_parameter('max_sca_iterations').value))

    # -- service -------------------------------------------------------------------------
    def on_solve(self, req: SolveBeamforming.Request, resp: SolveBeamforming.Response):
        t0 = time.monotonic()
        scn = self.scenario
        try:
            if req.scenario.num_antennas > 0:
                scn = scenario_from_msg(req.scenario, self.scenario)
            reason = validate_request(req, scn.num_antennas, scn.num_users)
        except (ScenarioError, ValueError) as exc:
            reason = f'invalid scenario override: {exc}'
        if reason:
            resp.success = False
            resp.message = reason
            self.get_logger().warning(f'solve request rejected: {reason}')
            return resp
        positions = np.array([[p.x, p.y] for p in req.positions])
        warm = None
        if req.warm_start:
            warm = [beams_from_msg(ws) if ws.w_real else None for ws in req.warm_start]
        try:
            results = slot_solver.solve_schedule(scn, positions, warm_starts=warm,
                                                 workers=int(self.get_parameter('workers').value),
                                                 options=self.solver_options())
        except Exception as exc:  # the service must answer, whatever the solver did
            resp.success = False
            resp.message = f'solver error: {type(exc).__name__}: {exc}'
            self.get_logger().error(resp.message)
            return resp
        starts = list(req.slot_start_s) or [0.0] * len(results)
        ends = list(req.slot_end_s) or [0.0] * len(results)
        for i, (res, pos) in enumerate(zip(results, positions)):
            m = slot_to_msg(res, i, pos, scn, starts[i], ends[i])
            m.header.stamp = self.get_clock().now().to_msg()
            resp.slots.append(m)
        bad = [i for i, r in enumerate(results) if r.status != 'optimal']
        resp.success = not bad
        resp.message = (f'{len(results)} slots in {time.monotonic() - t0:.2f} s' if not bad else
                        f'{len(bad)} of {len(results)} slots not optimal: ' +
                        '; '.join(f'slot {i}: {results[i].status} {results[i].message}' for i in bad[:5]))
        self.get_logger().info(f'solve: {resp.message}')
        return resp

    # -- beams in force ------------------------------------------------------------------
    def on_plan(self, msg: BeamformingSchedule) -> None:
        if not msg.slots:
            self.get_logger().warning('ignoring an empty beamforming plan')
            return
        try:
            for s in msg.slots:
                beams_from_msg(s)
        except ValueError as exc:
            self.get_logger().error(f'ignoring a malformed beamforming plan: {exc}')
            return
        self.plan = msg
        self.last_slot_published = -1
        self.get_logger().info(f'beamforming plan received: {len(msg.slots)} slots ({msg.scheme})')

    def on_odometry(self, msg: Odometry) -> None:
        if self.plan is None:
            return
        slots = self.plan.slots
        dur = self.scenario.horizon_s / len(slots)
        if plan_time(msg.header.stamp) < -1e-9:
            return
        slot = slot_of(plan_time(msg.header.stamp), dur, len(slots))
        if slot <= self.last_slot_published:
            return
        pos = np.array([msg.pose.pose.position.x, msg.pose.pose.position.y])
        if not np.all(np.isfinite(pos)):
            self.get_logger().warning('ignoring odometry with a non-finite position')
            return
        planned = slots[slot]
        if self.get_parameter('beam_mode').value == 'online':
            out = self.solve_online(slot, pos, planned)
        else:
            out = copy.deepcopy(planned)
            out.status = 'planned'
        out.slot = slot
        out.slot_start_s = slot * dur
        out.slot_end_s = (slot + 1) * dur
        out.header.stamp = msg.header.stamp
        out.header.frame_id = 'map'
        self.in_force_pub.publish(out)
        self.last_slot_published = slot

    def solve_online(self, slot: int, pos: np.ndarray, planned: SlotBeamforming) -> SlotBeamforming:
        warm = beams_from_msg(planned)  # (w, G_d) of the planned slot
        res = slot_solver.solve_slot(self.scenario, pos, warm_start=warm, options=self.solver_options())
        if res.status != 'optimal':
            self.get_logger().warning(f'online slot {slot}: {res.status} ({res.message}); '
                                      'keeping the planned beams')
            out = copy.deepcopy(planned)
            out.status = 'planned'
            out.message = f'online solve {res.status}: {res.message}'
            return out
        return slot_to_msg(res, slot, pos, self.scenario)


def main(args: list[str] | None = None) -> None:
    run_node(BeamformerNode, threads=2, args=args)


if __name__ == '__main__':
    main()
