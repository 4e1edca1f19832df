"""Online beams (beam_mode ``online``, beyond the paper): a slot's beams re-solved at the measured
position when the flight enters it, warm-started from the planned slot, for the slot's world
(:class:`OnlineWorld`): the users where their reports on ``isac/users`` predict them at the slot
(isac_common.user_prediction; absent users get no beam; the scenario's users until a report arrives)
and the points of the sensing tasks active in it (the latched ``isac/sensing/tasks``; the scenario's
targets until a task message arrives).  The slot's path is predicted from the measured state with
the plan's control held (:func:`predicted_path`).  No rclpy: the beamformer node feeds the inputs."""
from __future__ import annotations

import copy
from typing import Any, Callable, Optional

import numpy as np

from isac_beamformer import slot_solver, world_solve
from isac_beamformer.conversions import beams_from_msg, slot_to_msg
from isac_common.errors import InputError
from isac_common.scenario import Scenario
from isac_common.slot_world import SlotWorld
from isac_common.user_prediction import HeldReports, UserPredictor
from uav_dynamics_sim import vehicle_models


class OnlineWorld:
    """The users (their reports, held until the flight reaches their receipt stamp) and the
    sensing tasks the online beams of a slot serve."""

    def __init__(self, scenario: Scenario, users: UserPredictor) -> None:
        self.scenario = scenario
        self.users = users
        self.reports = HeldReports(users)   # held for their receipt stamp (sim time)
        self.sensing_tasks: Optional[list] = None    # the latched task set (None: none received yet)

    def hold(self, receipt_sim_s: float, reports: list) -> bool:
        """Hold one message's reports until the flight reaches their receipt stamp; True for the
        first reports heard (the beams follow the reports from then on)."""
        first = not self.reports.pending and not self.users.has_reports
        self.reports.hold(receipt_sim_s, reports)
        return first

    def slot_users(self, t_plan: float) -> tuple[np.ndarray, np.ndarray]:
        """(positions (M, 2), weights (M,), 0 = absent) of the users at plan time ``t_plan``: their
        reports' constant-velocity prediction; the scenario's users until a report arrives."""
        scn = self.scenario
        if not self.users.has_reports:
            return scn.users, scn.user_weights
        return self.users.world_at(t_plan, scn.users, scn.user_weights)

    def slot_targets(self, slot: int) -> tuple[np.ndarray, np.ndarray]:
        """(targets (J, 2), thresholds (J,)) the beams of ``slot`` serve: the points of the tasks active
        in it (isac_common.sensing_tasks.targets_for_slot), the scenario's before any task message."""
        from isac_common.sensing_tasks import targets_for_slot
        if self.sensing_tasks is None:
            return np.asarray(self.scenario.targets, float), np.asarray(self.scenario.gain_thresholds_w, float)
        return targets_for_slot(self.sensing_tasks, slot, self.scenario)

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


class ProfilesByRevision:
    """The plan's control profiles by revision, so that a slot's path is predicted with the profile
    of the revision whose beams are in force there, not with the newest received: a replan that
    arrives during slot s for boundary f > s (or one the plant refuses, arriving late) must not
    drive the prediction of slot s.  A revision-0 profile is a new initial plan: it replaces all."""

    def __init__(self) -> None:
        self.by_revision: dict[int, Any] = {}

    def offer(self, prof: Any) -> None:
        r = int(prof.revision)
        if r == 0:
            self.by_revision = {}
        self.by_revision[r] = prof

    def in_force(self, revision: int) -> Any:
        """The profile of ``revision`` (the beams' revision in force), or None when it has none (P0)."""
        return self.by_revision.get(int(revision))


def predicted_path(prof: Any, scenario: Scenario, slot: int, pos: np.ndarray, odom: Any, remaining_s: float,
                   position_mode: str) -> np.ndarray:
    """The rest of the slot's path: the model rolled out from the measured state (odometry ``odom``)
    with the control of the plan's profile ``prof`` for the slot held (feed-forward prediction,
    uav_dynamics_sim.predict); the measured point alone without a dynamic plan (P0) or in
    online_beam_position 'start'."""
    if (odom is None or prof is None or not vehicle_models.known(prof.model) or prof.num_controls == 0
            or position_mode != 'slot'):
        return pos
    from uav_dynamics_sim.conversions import state_from_odometry
    from uav_dynamics_sim.predict import predict_positions
    model = vehicle_models.get(prof.model).make(scenario.vehicle_params())
    nu = int(prof.num_controls)
    n = min(max(slot - (int(prof.first_slot) if prof.revision > 0 else 0), 0), len(prof.values) // nu - 1)
    u = np.asarray(prof.values[n * nu:(n + 1) * nu], float)
    x0 = state_from_odometry(prof.model, odom)      # its position is ``pos`` (the node's validated one)
    dt = float(prof.integration_step_s) or float(scenario.vehicle_params().integration_step_s)
    steps = int(round(max(remaining_s, 0.0) / dt))
    if steps < 1:
        return pos
    return predict_positions(model, x0, u, dt, steps)


def solve_online(world: OnlineWorld, slot: int, pos: np.ndarray, planned: Any, prof: Any, odom: Any,
                 remaining_s: float, t_plan: float | None, position_mode: str, options: slot_solver.SolverOptions,
                 warn: Callable[[str], None]) -> Any:
    """The SlotBeamforming of ``slot`` re-solved at ``pos`` over the slot's :func:`predicted_path`
    (a diverged prediction: the measured point only) for the slot's world, warm-started from the
    planned slot ``planned``; that planned slot (status 'planned', a message saying why) when the
    slot has no world or the solve is not optimal.  ``warn`` logs why."""
    scn = world.scenario
    warm = beams_from_msg(planned)  # (w, G_d) of the planned slot
    try:
        slot_world = world.slot_world(slot, t_plan)
    except InputError as exc:      # e.g. every user absent: nobody to serve, keep the plan
        warn(f'online slot {slot}: {exc}; keeping the planned beams')
        out = copy.deepcopy(planned)
        out.status, out.message = 'planned', f'no slot world: {exc}'
        return out
    try:
        points = predicted_path(prof, scn, slot, pos, odom, remaining_s, position_mode)
    except ValueError as exc:      # a diverged prediction: the measured point only
        warn(f'online slot {slot}: {exc}; beams for the measured point')
        points = pos
    res = world_solve.solve_world_slot(scn, slot_world, points, warm_start=warm, options=options)
    if res.status != 'optimal':
        warn(f'online slot {slot}: {res.status} ({res.message}); keeping the planned beams')
        out = copy.deepcopy(planned)
        out.status = 'planned'
        out.message = f'online solve {res.status}: {res.message}'
        return out
    out = slot_to_msg(res, slot, pos, scn)
    out.target_gains_w = out.target_gains_w[:scn.num_targets]   # task 0 first: the scenario's targets
    return out
