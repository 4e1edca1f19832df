"""`isac mission --oracle --tasks FILE` in one real mission (quick scenario, P0, sim time, --world walk):

- the oracle: OUT/scenario.yaml carries the world's true future tracks (the tracks of `--world walk
  --seed 5`) as its user_tracks, the world node runs the static profile on them, and the recorded
  ground truth equals the world `--world walk --seed 5` gives without --oracle (1e-9);
- the tasks file: copied to OUT/tasks.yaml, handed to the world node, whose one request is answered
  or given up exactly once (on a graph without the planner's task service: given up, logged once);
- the analysis draws the users' true and reported tracks and the per-user true rate; the
  visualizer's scenes show the users where the recorded truth puts them, not at take-off.
"""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from mission_run import run_isac   # noqa: E402

SEED = 5
TASKS = {'tasks': [{'task_id': 1, 'at_s': 2.0, 'center': [460.0, 525.0], 'size_x_m': 16.0, 'size_y_m': 8.0,
                    'grid_spacing_m': 4.0, 'gain_threshold_dbm': -40.0, 'start_s': 3.0, 'end_s': 9.0}]}


def plan_t(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec - 1.0     # sim time offset 1 s (isac_common.simtime)


@pytest.fixture(scope='module')
def oracle_mission(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('oracle_mission')
    params = tmp / 'params.yaml'
    params.write_text(yaml.safe_dump({'planner': {'ros__parameters': {'max_outer_iterations': 1}},
                                      'isac_world': {'ros__parameters': {'task_service_timeout_s': 2.0}}}))
    tasks = tmp / 'tasks.yaml'
    tasks.write_text(yaml.safe_dump(TASKS, sort_keys=False))
    out = tmp / 'run'
    r = run_isac('mission', '--scenario', 'quick', '--scheme', 'P0', '--params', str(params), '--world', 'walk',
                 '--seed', str(SEED), '--oracle', '--tasks', str(tasks), '--out', str(out), '--domain', 'auto',
                 '--figure-formats', 'png')
    # P0 with one iteration may miss the goal bound (exit 3: flown to the end, a verdict bound missed)
    assert r.returncode in (0, 3) and 'flight complete' in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    return out, tasks


def test_oracle_scenario_carries_the_true_tracks_and_the_truth_is_that_world(oracle_mission):
    from isac_common.scenario import load_scenario
    from isac_common.world import build_world
    from scene_check import decode
    out, _ = oracle_mission
    quick = load_scenario('quick')
    world = build_world(quick, 'walk', SEED)               # the world without --oracle
    written = yaml.safe_load((out / 'scenario.yaml').read_text())
    assert len(written['user_tracks']) == quick.num_users
    for entry, track in zip(written['user_tracks'], world.tracks):
        np.testing.assert_allclose(entry['waypoints'], track.waypoints, rtol=0, atol=1e-9)
    params = yaml.safe_load((out / 'params.yaml').read_text())['isac_world']['ros__parameters']
    assert params['world'] == 'static' and params['seed'] == SEED
    from bag_records import custom_record
    assert custom_record(out / 'bag')['world_profile'] == 'walk'
    msgs = decode(out / 'bag', ['/isac/world/users'])['/isac/world/users']
    t = np.array([plan_t(m.header.stamp) for m in msgs])
    p = np.array([[[q.x, q.y] for q in m.positions] for m in msgs])
    assert len(t) >= 100 and np.allclose(t, np.arange(len(t)) / 10.0, atol=1e-9)
    np.testing.assert_allclose(p, world.positions(t), rtol=0, atol=1e-9)
    assert np.max(np.linalg.norm(p[-1] - quick.users, axis=-1)) > 5.0      # they walked (1.5 m/s, 10 s)


def test_tasks_file_reaches_the_world_node_and_is_answered_or_given_up_once(oracle_mission):
    out, tasks = oracle_mission
    assert (out / 'tasks.yaml').read_bytes() == tasks.read_bytes()
    params = yaml.safe_load((out / 'params.yaml').read_text())['isac_world']['ros__parameters']
    assert params['tasks_file'] == str((out / 'tasks.yaml').resolve())
    log = (out / 'logs' / 'isac_world.log').read_text()
    lines = [ln for ln in log.splitlines() if 'sensing task 1' in ln]
    assert len(lines) == 1, log[-3000:]
    assert any(w in lines[0] for w in ('accepted, first slot', 'refused:', 'not available', 'no answer')), lines


def test_analysis_draws_the_tracks_and_the_true_rates(oracle_mission):
    from isac_analysis.figure_data import FigureData
    from scene_check import decode
    out, _ = oracle_mission
    figs = out / 'figures'
    for name in ('user_tracks', 'user_rates_true'):
        assert (figs / f'{name}.png').stat().st_size > 10_000, name
    fd = FigureData(figs)
    true = fd.table('user_tracks_true.csv')
    msgs = decode(out / 'bag', ['/isac/world/users'])['/isac/world/users']
    want = np.array([[q.x, q.y] for m in msgs for q in m.positions])
    np.testing.assert_allclose(np.c_[true['x_m'], true['y_m']], want, rtol=1e-9)
    rep = fd.table('user_tracks_reported.csv')
    reports = decode(out / 'bag', ['/isac/users'])['/isac/users']
    assert len(rep['user']) == sum(len(m.reports) for m in reports) > 0
    assert np.allclose(rep['receipt_t_s'] - rep['report_t_s'], 0.3, atol=1e-6)   # the default latency


def test_scenes_show_the_users_where_the_truth_puts_them(oracle_mission):
    from isac_common.scenario import load_scenario
    from scene_check import decode
    out, _ = oracle_mission
    quick = load_scenario('quick')
    got = decode(out / 'bag', ['/isac/markers', '/isac/world/users'])
    truth_t = np.array([plan_t(m.header.stamp) for m in got['/isac/world/users']])
    truth_p = np.array([[[q.x, q.y] for q in m.positions] for m in got['/isac/world/users']])
    flown = []
    for arr in got['/isac/markers']:
        users = [m for m in arr.markers if m.ns == 'users']
        if not users or not users[0].points:
            continue
        t = plan_t(users[0].header.stamp)
        if not 3.0 <= t <= truth_t[-1] + 1.0:   # in flight (a scene of the plan before it has the plan's stamp)
            continue
        pts = np.array([[q.x, q.y] for q in users[0].points])
        # a truth sample the visualizer held: at or before the scene, at most 1 s old (delivery order)
        near = (truth_t <= t + 1e-9) & (truth_t >= t - 1.0)
        assert near.any(), t
        assert min(np.max(np.abs(pts - truth_p[k])) for k in np.flatnonzero(near)) < 1e-9, t
        flown.append(np.max(np.linalg.norm(pts - quick.users, axis=-1)))
    assert flown and max(flown) > 2.0     # not the take-off positions
