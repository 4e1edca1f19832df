"""The tasks file of `isac mission --tasks` (isac_common.task_requests): the requests in the order they
are sent (at_s, the file's order among equal times), the srv's default spacing, and one-line refusals."""
from __future__ import annotations

import pytest
import yaml

from isac_common.errors import InputError
from isac_common.task_requests import load_task_requests, parse_task_requests

def rect() -> dict:
    return {'center': [460.0, 525.0], 'size_x_m': 16.0, 'size_y_m': 8.0, 'gain_threshold_dbm': -40.0,
            'start_s': 3.0, 'end_s': 9.0}


RECT = rect()


def test_requests_in_send_order_with_their_fields(tmp_path):
    f = tmp_path / 'tasks.yaml'
    f.write_text(yaml.safe_dump({'tasks': [
        {'task_id': 4, 'at_s': 5.0, **rect()},
        {'task_id': 2, 'at_s': 1.0, 'points': [[1.0, 2.0], [3.0, 4.5]], 'gain_threshold_dbm': -38.0,
         'start_s': 1.0, 'end_s': 2.0},
        {'task_id': 3, 'at_s': 5.0, **rect(), 'grid_spacing_m': 2.5}]}))
    reqs = load_task_requests(f)
    assert [r.task_id for r in reqs] == [2, 4, 3]
    assert reqs[0].points == ((1.0, 2.0), (3.0, 4.5)) and not reqs[0].is_rectangle
    assert reqs[1].is_rectangle and reqs[1].center == (460.0, 525.0) and reqs[1].grid_spacing_m == 8.0
    assert reqs[2].grid_spacing_m == 2.5 and (reqs[2].size_x_m, reqs[2].size_y_m) == (16.0, 8.0)
    assert (reqs[1].gain_threshold_dbm, reqs[1].start_s, reqs[1].end_s) == (-40.0, 3.0, 9.0)


@pytest.mark.parametrize('body,words', [
    ({'task': []}, ["'tasks'"]),
    ({'tasks': []}, ['1..100']),
    ({'tasks': [{'task_id': True, 'at_s': 1.0, **RECT}]}, ['task_id']),
    ({'tasks': [{'task_id': 1, 'at_s': '1', **RECT}]}, ['at_s', 'finite number']),
    ({'tasks': [{'task_id': 1, 'at_s': 1.0, **{k: v for k, v in RECT.items() if k != 'size_y_m'}}]}, ['size_y_m']),
    ({'tasks': [{'task_id': 1, 'at_s': 1.0, 'points': [], 'gain_threshold_dbm': -40.0, 'start_s': 0.0,
                 'end_s': 1.0}]}, ['points']),
])
def test_bad_requests_are_one_line(body, words):
    with pytest.raises(InputError) as e:
        parse_task_requests(body)
    assert '\n' not in str(e.value) and all(w in str(e.value) for w in words), str(e.value)
