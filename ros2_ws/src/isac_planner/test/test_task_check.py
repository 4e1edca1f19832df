"""The sensing-task check of the plan in force and the planner's task book (issue 26), against
closed forms of eq. (12)."""
from __future__ import annotations

import numpy as np

from isac_common import sensing_tasks as st
from isac_common.limits import DEFAULT_LIMITS
from isac_common.scenario import load_scenario
from isac_planner.task_check import TaskBook, plan_refusal, steered_lp_ratio

QUICK = load_scenario('quick')
T_PLAN = np.linspace(0.0, QUICK.horizon_s, 101)
POS_PLAN = QUICK.start + (QUICK.goal - QUICK.start) * (T_PLAN / QUICK.horizon_s)[:, None]   # straight line


def b(u: float, n: int) -> np.ndarray:
    return np.exp(1j * np.pi * u * np.arange(n))


def test_lp_certificate_of_one_point_is_the_steered_beam_gain() -> None:
    # one point, one position: the best S is all of P_max steered at it, gain P_max N / d^alpha (12)
    pos, q = np.array([[500.0, 525.0]]), np.array([[530.0, 565.0]])
    d2 = 30.0 ** 2 + 40.0 ** 2 + 100.0 ** 2
    best = QUICK.p_max_w * QUICK.num_antennas / d2
    th = np.array([best / 2.0])
    r = steered_lp_ratio(QUICK, pos, q, th)
    # the dictionary's nearest beam is a hair off the point; no PSD S with tr S <= P_max beats one beam
    assert 1.9 <= r <= 2.0 + 1e-9


def test_lp_certificate_is_a_lower_bound_of_an_explicit_two_beam_design() -> None:
    # two points far apart in u: splitting P_max between two steered beams gives each about half
    pos = np.array([[500.0, 500.0]])
    q = np.array([[500.0, 500.0], [500.0, 700.0]])
    d = np.sqrt(((pos - q) ** 2).sum(-1) + 100.0 ** 2)
    u = 100.0 / d
    N, P = QUICK.num_antennas, QUICK.p_max_w
    S = 0.5 * P * (np.outer(b(u[0], N), b(u[0], N).conj()) + np.outer(b(u[1], N), b(u[1], N).conj())) / N
    gains = np.array([np.real(b(u[j], N).conj() @ S @ b(u[j], N)) / d[j] ** 2 for j in range(2)])
    th = gains.copy()                       # thresholds met exactly by this S
    assert steered_lp_ratio(QUICK, pos, q, th) >= 0.99


def test_plan_check_refuses_a_task_the_planned_path_cannot_serve() -> None:
    zero = st.scenario_task(QUICK)
    # -3 dBm (5.0e-4 W) at (500, 525), right under the path: reachable (-2.2 dBm overhead), but in slot 9
    # the plan is 40-54 m from it: P_max N / (54^2 + 100^2) = 4.65e-4 W, short even with one beam
    task = st.task_from_request(7, (500.0, 525.0), 8.0, 8.0, 8.0, [], -3.0, 0.0, 10.0, now_s=0.0, horizon_s=10.0,
                                slot_duration_s=1.0, active_ids=[0])
    why, unverified = plan_refusal(QUICK, [zero], task, T_PLAN, POS_PLAN)
    assert why.startswith('the plan in force cannot serve it') and unverified == []
    # the reason is true by the closed form: some planned position of an active slot is too far for one beam
    d2 = ((POS_PLAN[:, None, :] - task.points[None]) ** 2).sum(-1) + 100.0 ** 2
    assert np.min(QUICK.p_max_w * QUICK.num_antennas / d2) < task.threshold_w


def test_plan_check_accepts_the_isotropic_case() -> None:
    zero = st.scenario_task(QUICK)
    task = st.task_from_request(7, (560.0, 470.0), 40.0, 20.0, 8.0, [], -40.0, 0.0, 10.0, now_s=0.0,
                                horizon_s=10.0, slot_duration_s=1.0, active_ids=[0])
    # isotropic P_max / d^2 at the farthest pair (< 200 m): > 1.2e-5 W >> 1e-7 W
    assert plan_refusal(QUICK, [zero], task, T_PLAN, POS_PLAN) == ('', [])


def test_task_book_refusal_changes_nothing_and_removal_rules() -> None:
    book = TaskBook(QUICK, DEFAULT_LIMITS)
    assert [t.task_id for t in book.tasks()] == [0]
    args = dict(now_s=1.0, position_now=QUICK.start, plan_path=(T_PLAN, POS_PLAN))
    ok, why, task, first = book.add(5, (560.0, 470.0), 40.0, 20.0, 8.0, [], 10.0, 2.0, 10.0, **args)
    assert not ok and 'out of reach' in why and task is None and [t.task_id for t in book.tasks()] == [0]
    ok, why, task, first = book.add(5, (560.0, 470.0), 40.0, 20.0, 8.0, [], -40.0, 2.0, 10.0, **args)
    assert ok and first == 3 and [t.task_id for t in book.tasks()] == [0, 5], why
    ok, why, *_ = book.add(5, (560.0, 470.0), 40.0, 20.0, 8.0, [], -40.0, 2.0, 10.0, **args)
    assert not ok and 'in use' in why
    assert book.remove(0, 2.0)[0] is False and book.remove(9, 2.0)[0] is False
    removed, why, first = book.remove(5, 4.5)
    assert removed and first == 5 and [t.task_id for t in book.tasks()] == [0]
