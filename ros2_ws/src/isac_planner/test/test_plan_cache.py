"""The plan cache (isac_planner.plan_cache): the key changes with every input that decides a plan
and with nothing else; an accepted plan comes back equal; anything but an accepted plan under the
key is a miss."""
import dataclasses
import pickle

import numpy as np
import pytest

from isac_planner import plan_cache
from quick_plans import planned

SCN = 'name: quick\naltitude: 100.0\n'
PLANNER = {'scheme': 'P2', 'max_outer_iterations': 1, 'scenario': '/tmp/a/scenario.yaml'}
BEAMS = {'beam_mode': 'planned', 'scenario': '/tmp/a/scenario.yaml'}


def test_the_key_follows_every_input_and_not_the_runs_own_paths():
    k = plan_cache.cache_key(SCN, PLANNER, BEAMS, 'c0')
    assert k == plan_cache.cache_key(SCN, dict(reversed(list(PLANNER.items()))), BEAMS, 'c0')
    # this run's file paths and the cache's own parameters are not inputs of the plan
    moved = {**PLANNER, 'scenario': '/elsewhere/scenario.yaml', 'plan_cache_dir': '/c', 'plan_cache_key': 'x'}
    assert k == plan_cache.cache_key(SCN, moved, {**BEAMS, 'scenario': '/b'}, 'c0')
    others = [plan_cache.cache_key(SCN + 'v_max: 29.0\n', PLANNER, BEAMS, 'c0'),
              plan_cache.cache_key(SCN, {**PLANNER, 'max_outer_iterations': 2}, BEAMS, 'c0'),
              plan_cache.cache_key(SCN, PLANNER, {**BEAMS, 'beam_mode': 'online'}, 'c0'),
              plan_cache.cache_key(SCN, PLANNER, BEAMS, 'c1')]
    assert len({k, *others}) == 5


def test_the_code_digest_sees_every_source_change(tmp_path):
    pkg = tmp_path / 'pkg'
    (pkg / 'sub').mkdir(parents=True)
    (pkg / 'a.py').write_text('x = 1\n')
    (pkg / 'sub' / 'b.yaml').write_text('k: 1\n')
    (pkg / 'notes.txt').write_text('not code')
    d0 = plan_cache.code_digest([pkg])
    (pkg / 'notes.txt').write_text('still not code')
    assert plan_cache.code_digest([pkg]) == d0
    (pkg / 'sub' / 'b.yaml').write_text('k: 2\n')
    d1 = plan_cache.code_digest([pkg])
    (pkg / 'a.py').rename(pkg / 'c.py')          # a moved file is another code base
    assert len({d0, d1, plan_cache.code_digest([pkg])}) == 3
    assert len(plan_cache.planning_code_digest()) == 64


def test_an_accepted_plan_comes_back_equal_and_nothing_else_is_a_hit(tmp_path):
    res, _ = planned('P0')
    assert res.success
    path = plan_cache.store(tmp_path / 'cache', 'k1', res)
    assert path is not None and path.is_file()
    back = plan_cache.load(tmp_path / 'cache', 'k1')
    assert back is not None and back.avg_rate == res.avg_rate and back.scheme == res.scheme
    np.testing.assert_array_equal(back.trajectory.position, res.trajectory.position)
    for a, b in zip(back.beams, res.beams):
        np.testing.assert_array_equal(a.w, b.w)
        np.testing.assert_array_equal(a.gd, b.gd)
    assert plan_cache.load(tmp_path / 'cache', 'other') is None
    # a plan that fails its acceptance test is neither stored nor read back
    failed = dataclasses.replace(res, success=False, status=3)
    assert plan_cache.store(tmp_path / 'cache', 'k2', failed) is None
    plan_cache.entry_path(tmp_path / 'cache', 'k2').write_bytes(pickle.dumps(failed))
    assert plan_cache.load(tmp_path / 'cache', 'k2') is None
    # a torn or foreign entry is a miss, not an error
    plan_cache.entry_path(tmp_path / 'cache', 'k3').write_bytes(pickle.dumps(res)[:100])
    plan_cache.entry_path(tmp_path / 'cache', 'k4').write_bytes(pickle.dumps({'not': 'a plan'}))
    assert plan_cache.load(tmp_path / 'cache', 'k3') is None and plan_cache.load(tmp_path / 'cache', 'k4') is None
    assert not list((tmp_path / 'cache').glob('.tmp-*'))
