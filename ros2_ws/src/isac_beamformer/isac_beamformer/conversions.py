"""Conversions between the plain-Python beamforming objects and isac_msgs messages.

No rclpy import: message classes are plain Python. Layouts follow SlotBeamforming.msg:
w as M x N row-major (row m is w_m), G_d as N x N row-major, in the paper's watt units.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from isac_common.limits import Limits
from isac_common.scenario import Scenario, scenario_from_dict
from isac_common.slot_world import SlotWorld


def point(x: float, y: float, z: float = 0.0) -> Any:
    from geometry_msgs.msg import Point
    return Point(x=float(x), y=float(y), z=float(z))


def scenario_to_msg(scn: Scenario) -> Any:
    """isac_msgs/Scenario of a scenario (stamp and frame left to the caller)."""
    from isac_msgs.msg import Scenario as ScenarioMsg
    m = ScenarioMsg()
    m.header.frame_id = 'map'
    m.name = scn.name
    m.altitude = float(scn.altitude)
    m.num_antennas = int(scn.num_antennas)
    m.p_max_w = float(scn.p_max_w)
    m.beta0 = float(scn.beta0)
    m.noise_power_w = float(scn.noise_power_w)
    m.path_loss_exponent = float(scn.path_loss_exponent)
    m.v_max = float(scn.v_max)
    m.users = [point(x, y) for x, y in scn.users]
    m.user_weights = [float(v) for v in scn.user_weights]
    m.targets = [point(x, y) for x, y in scn.targets]
    m.gain_thresholds_w = [float(v) for v in scn.gain_thresholds_w]
    m.start = point(scn.start[0], scn.start[1], scn.altitude)
    m.goal = point(scn.goal[0], scn.goal[1], scn.altitude)
    m.horizon_s = float(scn.horizon_s)
    m.num_slots = int(scn.num_slots)
    return m


def scenario_from_msg(m: Any, base: Scenario, limits: Limits | None = None) -> Scenario:
    """Scenario from an isac_msgs/Scenario; fields the message lacks (vehicle, initial
    states) come from ``base``. Raises ScenarioError on invalid content or sizes over ``limits``."""
    d = base.to_dict()
    d.update({
        'name': m.name or base.name, 'altitude': m.altitude, 'num_antennas': int(m.num_antennas),
        'p_max_w': m.p_max_w, 'beta0': m.beta0, 'noise_power_w': m.noise_power_w,
        'path_loss_exponent': m.path_loss_exponent, 'v_max': m.v_max,
        'users': [[p.x, p.y] for p in m.users], 'user_weights': list(m.user_weights),
        'targets': [[p.x, p.y] for p in m.targets], 'gain_thresholds_w': list(m.gain_thresholds_w),
        'start': [m.start.x, m.start.y], 'goal': [m.goal.x, m.goal.y],
        'horizon_s': m.horizon_s, 'num_slots': int(m.num_slots),
    })
    return scenario_from_dict(d, source='message', limits=limits)


def slot_to_msg(res: Any, slot: int, position: np.ndarray, scn: Scenario,
                slot_start_s: float = 0.0, slot_end_s: float = 0.0) -> Any:
    """isac_msgs/SlotBeamforming of a slot_solver result."""
    from isac_msgs.msg import SlotBeamforming
    w = np.asarray(res.w, dtype=complex)
    gd = np.asarray(res.gd, dtype=complex)
    m = SlotBeamforming()
    m.header.frame_id = 'map'
    m.slot = int(slot)
    m.slot_start_s = float(slot_start_s)
    m.slot_end_s = float(slot_end_s)
    m.uav_position = point(position[0], position[1], scn.altitude)
    m.num_antennas = int(scn.num_antennas)
    m.num_users = int(scn.num_users)
    m.w_real = w.real.ravel().tolist()
    m.w_imag = w.imag.ravel().tolist()
    m.gd_real = gd.real.ravel().tolist()
    m.gd_imag = gd.imag.ravel().tolist()
    m.user_rates = [float(v) for v in np.asarray(res.user_rates).ravel()]
    m.weighted_sum_rate = float(res.weighted_sum_rate)
    m.target_gains_w = [float(v) for v in np.asarray(res.target_gains_w).ravel()]
    m.power_w = float(res.power_w)
    m.sca_iterations = int(res.sca_iterations)
    m.solve_time_s = float(res.solve_time_s)
    m.status = str(res.status)
    m.message = str(getattr(res, 'message', '') or '')
    return m


def beams_from_msg(m: Any) -> tuple[np.ndarray, np.ndarray]:
    """(w (M, N), G_d (N, N)) complex arrays of a SlotBeamforming; ValueError on bad sizes."""
    n, k = int(m.num_antennas), int(m.num_users)
    if n <= 0:
        raise ValueError('num_antennas must be positive')
    for name, size in (('w_real', k * n), ('w_imag', k * n), ('gd_real', n * n), ('gd_imag', n * n)):
        if len(getattr(m, name)) != size:
            raise ValueError(f'{name} has {len(getattr(m, name))} values, expected {size}')
    w = (np.asarray(m.w_real, float) + 1j * np.asarray(m.w_imag, float)).reshape(k, n)
    gd = (np.asarray(m.gd_real, float) + 1j * np.asarray(m.gd_imag, float)).reshape(n, n)
    if not (np.all(np.isfinite(w)) and np.all(np.isfinite(gd))):
        raise ValueError('beams contain NaN or inf')
    return w, gd


def slot_result_from_msg(m: Any, scn: Scenario) -> Any:
    """A slot_solver.SlotResult from a SlotBeamforming (e.g. a service answer)."""
    from isac_beamformer.slot_solver import SlotResult
    w, gd = beams_from_msg(m)
    return SlotResult(position=np.array([m.uav_position.x, m.uav_position.y]), w=w, gd=gd,
                      user_rates=np.asarray(m.user_rates, dtype=float),
                      weighted_sum_rate=float(m.weighted_sum_rate),
                      target_gains_w=np.asarray(m.target_gains_w, dtype=float),
                      gain_thresholds_w=np.asarray(scn.gain_thresholds_w, dtype=float),
                      power_w=float(m.power_w), status=m.status, message=m.message,
                      sca_iterations=int(m.sca_iterations), solve_time_s=float(m.solve_time_s),
                      min_gain_ratio=float('nan'))


def slot_worlds_from_request(req: Any, scn: Scenario) -> list[SlotWorld] | None:
    """The per-slot worlds of a SolveBeamforming request (validated by
    isac_common.validation.slot_fields first), or None when it gives none (the scenario's users
    and targets in every slot: today's request).  A field left empty takes the scenario's value
    in every slot."""
    users, wts = req.slot_users, req.slot_user_weights
    counts = list(req.slot_target_counts)
    if not (len(users) or len(wts) or counts):
        return None
    m = scn.num_users
    n = len(users) // m if len(users) else (len(wts) // m if len(wts) else len(counts))
    xy = np.array([[p.x, p.y] for p in users], float).reshape(n, m, 2) if len(users) else None
    rho = np.asarray(wts, float).reshape(n, m) if len(wts) else None
    tg = np.array([[p.x, p.y] for p in req.slot_targets], float).reshape(-1, 2)
    th = np.asarray(req.slot_target_thresholds_w, float)
    ends = np.cumsum(counts) if counts else None
    out = []
    for k in range(n):
        a, b = (int(ends[k] - counts[k]), int(ends[k])) if counts else (0, 0)
        out.append(SlotWorld(users=scn.users if xy is None else xy[k],
                             user_weights=scn.user_weights if rho is None else rho[k],
                             targets=scn.targets if not counts else tg[a:b],
                             gain_thresholds_w=scn.gain_thresholds_w if not counts else th[a:b]))
    return out


def slot_worlds_to_request(req: Any, worlds: list[SlotWorld]) -> Any:
    """Fill the per-slot fields of a SolveBeamforming request from one world per slot (a client's
    side of :func:`slot_worlds_from_request`); returns ``req``."""
    req.slot_users = [point(x, y) for w in worlds for x, y in w.users]
    req.slot_user_weights = [float(v) for w in worlds for v in w.user_weights]
    req.slot_target_counts = [len(w.targets) for w in worlds]
    req.slot_targets = [point(x, y) for w in worlds for x, y in w.targets]
    req.slot_target_thresholds_w = [float(v) for w in worlds for v in w.gain_thresholds_w]
    return req


# -- sensing tasks (isac_common.sensing_tasks; issue 26) ------------------------------------------
def sensing_task_to_msg(task: Any, altitude: float = 0.0) -> Any:
    """isac_msgs/SensingTask of a :class:`isac_common.sensing_tasks.SensingTask` (points at z = 0;
    the threshold is the task's largest, see SensingTask.threshold_w)."""
    from isac_msgs.msg import SensingTask as SensingTaskMsg
    return SensingTaskMsg(task_id=int(task.task_id), points=[point(x, y) for x, y in task.points],
                          gain_threshold_w=float(task.threshold_w), start_s=float(task.start_s),
                          end_s=float(task.end_s), request_s=float(task.request_s),
                          description=str(task.description))


def sensing_task_from_msg(m: Any, scn: Scenario | None = None) -> Any:
    """A SensingTask of an isac_msgs/SensingTask (or a bag's record of one): task 0 with ``scn``
    given is the scenario's own (its per-target thresholds); InputError (a ValueError) on non-finite content."""
    from isac_common.errors import InputError
    from isac_common.sensing_tasks import SensingTask, scenario_task
    if int(m.task_id) == 0 and scn is not None:
        return scenario_task(scn)
    pts = np.array([[float(p.x), float(p.y)] for p in m.points], float).reshape(-1, 2)
    vals = [float(m.gain_threshold_w), float(m.start_s), float(m.end_s), float(m.request_s)]
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(vals))) or len(pts) == 0 or vals[0] < 0:
        raise InputError(f'sensing task {int(m.task_id)}: points, threshold and times must be finite, at least one point')
    return SensingTask(int(m.task_id), pts, np.full(len(pts), vals[0]), vals[1], vals[2], vals[3],
                       str(m.description))


def sensing_tasks_to_msg(tasks: Any, stamp: Any = None) -> Any:
    """isac_msgs/SensingTasks of a task set (task order kept; stamp and frame set)."""
    from isac_msgs.msg import SensingTasks
    m = SensingTasks(tasks=[sensing_task_to_msg(t) for t in tasks])
    m.header.frame_id = 'map'
    if stamp is not None:
        m.header.stamp = stamp
    return m


def sensing_tasks_from_msg(m: Any, scn: Scenario | None = None, max_points: int | None = None) -> list:
    """The task list of an isac_msgs/SensingTasks (a subscription's validator); InputError on a bad
    task, duplicate ids or more than ``max_points`` points in all."""
    from isac_common.errors import InputError
    if max_points is not None and sum(len(t.points) for t in m.tasks) > max_points:
        raise InputError(f'more than {max_points} sensing points in the task set')
    tasks = [sensing_task_from_msg(t, scn) for t in m.tasks]
    ids = [t.task_id for t in tasks]
    if len(set(ids)) != len(ids):
        raise InputError(f'duplicate task ids {sorted(ids)}')
    return tasks
