"""The planner node's plain parts (no ROS graph): one planning run at a time (planning_run.RunSlot),
and the plan in force's path for the sensing-task check (task_service.TaskService.plan_published:
a revision replaces the remainder from its first time)."""
import threading
from types import SimpleNamespace

import numpy as np

from isac_common.limits import DEFAULT_LIMITS
from isac_common.scenario import load_scenario
from isac_planner.planning_run import RunSlot
from isac_planner.task_service import TaskService


def test_one_run_at_a_time_and_only_the_run_ends_itself():
    slot, release, inside = RunSlot(), threading.Event(), threading.Event()
    ended_from_outside = []

    def run():
        inside.set()
        release.wait(30)
        slot.end()

    assert slot.start(run)
    assert inside.wait(30)
    assert not slot.start(run)                      # 'already planning'
    t = threading.Thread(target=lambda: (slot.end(), ended_from_outside.append(slot.worker is not None)))
    t.start()
    t.join(30)
    assert ended_from_outside == [True]             # another thread cannot end the run
    worker = slot.worker
    release.set()
    worker.join(30)
    assert slot.worker is None and slot.start(lambda: slot.end())


def _res(t, xy, revision=0):
    pos = np.column_stack([xy, np.full(len(t), 100.0)])
    return SimpleNamespace(trajectory=SimpleNamespace(t=np.asarray(t, float), position=pos), revision=revision)


def test_a_revision_replaces_the_remainder_of_the_path_in_force():
    tasks = TaskService(load_scenario('quick'), DEFAULT_LIMITS, 1.0, out=None, log=None)
    tasks.plan_published(_res([0.0, 1.0, 2.0, 3.0], np.array([[0, 0], [1, 0], [2, 0], [3, 0]], float)))
    tasks.plan_published(_res([2.0, 2.5, 3.0], np.array([[2, 5], [2.5, 5], [3, 5]], float), revision=1))
    t, p = tasks.plan_path
    np.testing.assert_array_equal(t, [0.0, 1.0, 2.0, 2.5, 3.0])
    np.testing.assert_array_equal(p, [[0, 0], [1, 0], [2, 5], [2.5, 5], [3, 5]])
    tasks.plan_published(_res([0.0, 3.0], np.array([[9, 9], [8, 8]], float)))       # a new plan: all of it
    np.testing.assert_array_equal(tasks.plan_path[1], [[9, 9], [8, 8]])
