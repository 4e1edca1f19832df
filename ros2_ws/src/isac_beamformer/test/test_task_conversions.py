"""Sensing-task messages (issue 26): round trip, task 0 from the scenario, and the bad sets a
subscriber drops (InputError, never a crash)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from isac_beamformer.conversions import (point, sensing_task_from_msg, sensing_task_to_msg, sensing_tasks_from_msg,
                                         sensing_tasks_to_msg)
from isac_common import sensing_tasks as st
from isac_common.errors import InputError
from isac_common.scenario import load_scenario

QUICK = load_scenario('quick')


def _task() -> st.SensingTask:
    return st.task_from_request(4, (560.0, 470.0), 16.0, 8.0, 8.0, [], -30.0, 3.0, 9.0, now_s=2.0, horizon_s=10.0,
                                slot_duration_s=1.0, active_ids=[0])


def test_round_trip_and_task_zero() -> None:
    t = _task()
    msg = sensing_tasks_to_msg([st.scenario_task(QUICK), t])
    assert [k.task_id for k in msg.tasks] == [0, 4] and msg.header.frame_id == 'map'
    back = sensing_tasks_from_msg(msg, QUICK)
    np.testing.assert_array_equal(back[0].points, QUICK.targets)
    np.testing.assert_array_equal(back[1].points, t.points)
    assert back[1].threshold_w == pytest.approx(1e-6) and (back[1].start_s, back[1].end_s, back[1].request_s) == (3.0, 9.0, 2.0)
    assert back[1].effective_window(1.0) == (4.0, 9.0)


@pytest.mark.parametrize('bad', ['nan_point', 'nan_threshold', 'no_points', 'duplicate'])
def test_bad_task_sets_raise_input_error(bad: str) -> None:
    msg = sensing_tasks_to_msg([st.scenario_task(QUICK), _task()])
    k = msg.tasks[1]
    if bad == 'nan_point':
        k.points[0] = point(math.nan, 1.0)
    elif bad == 'nan_threshold':
        k.gain_threshold_w = math.nan
    elif bad == 'no_points':
        k.points = []
    else:
        msg.tasks.append(sensing_task_to_msg(_task()))
    with pytest.raises(InputError):
        sensing_tasks_from_msg(msg, QUICK)


def test_too_many_points_in_all_raise_before_conversion() -> None:
    msg = sensing_tasks_to_msg([st.scenario_task(QUICK), _task()])
    with pytest.raises(InputError, match='more than 10 sensing points'):
        sensing_tasks_from_msg(msg, QUICK, max_points=10)
    assert sensing_task_from_msg(msg.tasks[1]).num_points == 6
