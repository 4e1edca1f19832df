"""Can the plan in force serve a set of sensing tasks? (issue 26 item 3; no rclpy)

A power-only sensing-feasibility test of the plan's positions: for every slot in which a new task
is active, do beams exist (any S = sum_m w_m w_m^H + G_d >= 0 with tr S <= P_max) whose received
gain (12) meets the thresholds of every task active in that slot at every sampled position of the
plan in that slot? Communication is ignored (a task refused here is refused whatever the rates).

- A certificate first (no solver): the isotropic S = (P_max / N) I gives b^H S b = P_max at every
  point, so P_max / d^alpha >= Theta^th at every (position, point) pair means feasible.
- Else a second certificate, a linear programme (ms): S = sum_k lambda_k P_max b(u_k) b(u_k)^H / N,
  lambda >= 0, sum lambda <= 1, over a dictionary of steered beams. The steering vector (5)-(6)
  depends on u = z_u / d only, b_n(u) = exp(i pi n u), so every point's gain is
  P_max sum_k lambda_k |b(u)^H b(u_k)|^2 / (N d^alpha); the beams are steered at ``LP_BEAMS`` values of
  u over the points' range (grown by a beam width 2 / N). max t subject to gain >= t Theta^th at every
  (position, point) pair; t >= 1 is a certificate (a PSD S with tr S <= P_max).
- Else, while ``budget_s`` lasts (it bounds the LPs too), the slot solver's own max-min sensing design through its public
  API, :func:`isac_beamformer.slot_solver.solve_slot` with no SCA iterations and no polish: it
  returns status 'infeasible' (with the best min gain ratio) when no beam meets (12) on the path,
  and stops after the sensing design otherwise (measured 0.7-2.4 s per slot on a loaded machine:
  hence the budget). Slots left unverified when the budget runs out are named in the answer, not
  refused (nothing showed they cannot be served).
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from isac_common import sensing_tasks as st
from isac_common.units import ratio_db

POSITIONS_PER_SLOT = 5        # plan positions sampled per slot (both ends included)
LP_BEAMS = 48                 # steered beams of the LP certificate


def slot_path(t_plan: np.ndarray, pos_plan: np.ndarray, slot: int, slot_duration_s: float,
              k: int = POSITIONS_PER_SLOT) -> np.ndarray:
    """``k`` positions (k, 2) of the planned trajectory in ``slot``, evenly spaced in time, ends included."""
    ts = np.linspace(slot * slot_duration_s, (slot + 1) * slot_duration_s, k)
    return np.column_stack([np.interp(ts, t_plan, pos_plan[:, 0]), np.interp(ts, t_plan, pos_plan[:, 1])])


def _isotropic_ok(scn: Any, path: np.ndarray, pts: np.ndarray, th: np.ndarray) -> bool:
    d2 = ((path[:, None, :] - pts[None, :, :]) ** 2).sum(-1) + scn.altitude ** 2
    return bool(np.all(scn.p_max_w / d2 ** (0.5 * scn.path_loss_exponent) >= th[None, :]))


def steered_lp_ratio(scn: Any, path: np.ndarray, pts: np.ndarray, th: np.ndarray, beams: int = LP_BEAMS) -> float:
    """Largest t of the LP certificate (module docstring): a lower bound of the max-min gain ratio
    min Theta_r / Theta^th over the (position, point) pairs achievable with tr S <= P_max."""
    from scipy.optimize import linprog
    N, a = scn.num_antennas, scn.path_loss_exponent
    d = np.sqrt(((path[:, None, :] - pts[None, :, :]) ** 2).sum(-1) + scn.altitude ** 2).ravel()   # (KJ,)
    u = scn.altitude / d
    uk = np.linspace(u.min() - 2.0 / N, u.max() + 2.0 / N, beams)
    n = np.arange(N)
    # |b(u)^H b(u_k)|^2 for every pair, exactly (no small-angle approximation)
    F = np.abs(np.exp(1j * np.pi * np.subtract.outer(uk, u)[..., None] * n).sum(-1)) ** 2    # (B, KJ)
    G = scn.p_max_w * F / (N * d[None, :] ** a) / np.tile(th, len(path))[None, :]          # gain ratio per unit lambda
    # variables (lambda_1..B, t): max t  s.t.  t - G^T lambda <= 0,  sum lambda <= 1
    B = len(uk)
    A = np.hstack([-G.T, np.ones((G.shape[1], 1))])
    A = np.vstack([A, np.r_[np.ones(B), 0.0][None, :]])
    b = np.r_[np.zeros(G.shape[1]), 1.0]
    res = linprog(np.r_[np.zeros(B), -1.0], A_ub=A, b_ub=b, bounds=[(0, None)] * (B + 1), method='highs')
    return float(-res.fun) if res.status == 0 else 0.0


def plan_refusal(scn: Any, tasks: Sequence[st.SensingTask], new: st.SensingTask, t_plan: np.ndarray,
                 pos_plan: np.ndarray, from_slot: int = 0, budget_s: float = 1.0) -> tuple[str, list[int]]:
    """('', unverified slots) if the plan (waypoint times ``t_plan`` (K,), positions ``pos_plan`` (K, 2))
    admits beams meeting every active task's thresholds in every slot >= ``from_slot`` where ``new`` is
    active (or could not be decided within ``budget_s`` of solver time: those slots are listed); else
    (the one-line reason naming the first slot that cannot, [])."""
    import time
    from isac_beamformer import slot_solver
    opts = slot_solver.SolverOptions(max_iterations=0, max_slot_iterations=0, polish=False, guess_users=False)
    dur = scn.slot_duration_s
    every = [*tasks, new]
    deadline = time.monotonic() + budget_s
    hard: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
    unverified: list[int] = []
    for s in range(max(from_slot, 0), scn.num_slots):
        if not st.active_in_slot(new, s, dur):
            continue
        pts, th, _ = st.active_points(every, s, dur)
        path = slot_path(t_plan, pos_plan, s, dur)
        # necessary: each pair within the single-beam bound P_max N / d^alpha at the planned position
        d2 = ((path[:, None, :] - pts[None, :, :]) ** 2).sum(-1) + scn.altitude ** 2
        worst = float(np.min(scn.p_max_w * scn.num_antennas / d2 ** (0.5 * scn.path_loss_exponent) / th[None, :]))
        if worst < 1.0:
            return (f'the plan in force cannot serve it: in slot {s} a point is {float(ratio_db(worst, 1.0)):+.2f} dB '
                    'short of its threshold even with all of P_max in one beam at it', [])
        if _isotropic_ok(scn, path, pts, th):
            continue
        if time.monotonic() > deadline:
            unverified.append(s)
        elif steered_lp_ratio(scn, path, pts, th) < 1.0:
            hard.append((s, path, pts, th))
    for s, path, pts, th in hard:
        if time.monotonic() > deadline:
            unverified.append(s)
            continue
        res = slot_solver.solve_slot(scn.replace(targets=pts, gain_thresholds_w=th), path, options=opts)
        if res.status == 'infeasible':
            return (f'the plan in force cannot serve it: in slot {s} no beam meets the active tasks\' thresholds '
                    f'along the planned path (best min gain ratio {float(ratio_db(res.min_gain_ratio, 1.0)):+.2f} dB)', [])
        if res.status != 'optimal':
            unverified.append(s)
    return '', sorted(unverified)


class TaskBook:
    """The planner's sensing tasks (task 0 first, then in order of acceptance) and the decisions on
    add / remove requests. Thread-safe: the services change it, the node publishes snapshots. A
    refused request changes nothing."""

    def __init__(self, scn: Any, limits: Any, budget_s: float = 1.0) -> None:
        import threading
        import scipy.optimize  # noqa: F401 - imported now, not inside the first answer (seconds on a loaded machine)
        from isac_beamformer import slot_solver  # noqa: F401
        self.scn, self.limits, self.budget_s = scn, limits, float(budget_s)
        self._lock = threading.Lock()
        self._tasks: list[st.SensingTask] = [st.scenario_task(scn)]

    def tasks(self) -> list[st.SensingTask]:
        with self._lock:
            return list(self._tasks)

    def add(self, task_id: Any, center: Sequence[float], size_x_m: float, size_y_m: float, spacing_m: float,
            points: Sequence[Sequence[float]], threshold_dbm: float, start_s: float, end_s: float, *, now_s: float,
            position_now: np.ndarray, plan_path: tuple[np.ndarray, np.ndarray] | None
            ) -> tuple[bool, str, st.SensingTask | None, int]:
        """(accepted, one-line reason, the task, its first slot). Validation, then the reachability
        bound from ``position_now`` at ``now_s``, then the plan in force (``plan_path`` = (t, positions);
        None before a plan exists: reachability only)."""
        scn = self.scn
        dur = scn.slot_duration_s
        with self._lock:        # one decision at a time: two requests cannot both take an id
            try:
                task = st.task_from_request(task_id, center, size_x_m, size_y_m, spacing_m, points, threshold_dbm,
                                            start_s, end_s, now_s=now_s, horizon_s=scn.horizon_s,
                                            slot_duration_s=dur, active_ids=[t.task_id for t in self._tasks],
                                            limits=self.limits)
            except st.TaskRefused as exc:
                return False, exc.detail, None, 0
            why = (st.slot_union_refusal(self._tasks, task, dur, scn.num_slots, self.limits)
                   or st.reachability_refusal(task, scn, now_s, np.asarray(position_now, float)))
            unverified: list[int] = []
            if not why and plan_path is not None:
                now_slot = int(np.floor(now_s / dur + 1e-9)) + 1      # slots not yet entered
                why, unverified = plan_refusal(scn, self._tasks, task, plan_path[0], plan_path[1],
                                               from_slot=now_slot, budget_s=self.budget_s)
            if why:
                return False, why, None, 0
            self._tasks.append(task)
        first = task.first_slot(dur, scn.num_slots)
        lo, hi = task.effective_window(dur)
        note = ('' if plan_path is not None else '; no plan yet: checked against reachability only') + (
            f'; sensing of slots {unverified} not verified within the {self.budget_s:g} s check budget'
            if unverified else '')
        return True, (f'accepted task {task.task_id}: {task.description}; required over [{lo:.2f}, {hi:.2f}] s, '
                      f'from slot {first}{note}'), task, first

    def remove(self, task_id: Any, now_s: float) -> tuple[bool, str, int]:
        """(removed, one-line reason, first slot no longer required: the next boundary)."""
        first = min(int(np.floor(now_s / self.scn.slot_duration_s + 1e-9)) + 1, self.scn.num_slots)
        with self._lock:
            if int(task_id) == 0:
                return False, 'task 0 is the scenario\'s own sensing area: it cannot be removed', 0
            keep = [t for t in self._tasks if t.task_id != int(task_id)]
            if len(keep) == len(self._tasks):
                return False, f'no active task {int(task_id)}', 0
            self._tasks = keep
        return True, f'removed task {int(task_id)} at {now_s:.2f} s: not required from then on (beams from slot {first})', first
