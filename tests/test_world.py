"""The world node in a real mission (quick scenario, cheapest scheme, sim time): with --world walk
the bag records the ground truth (isac/world/users) and the users' reports (isac/users), decoded
with rosbags from the bag's own definitions; the truth moves at 1.5 m/s from the scenario's
positions and is the world of the mission's --seed; the reports lag the truth by the latency.
The static world (the default) is checked on the shared quick mission in test_mission.py.
Also: the world's random stream leaves the plant's disturbance stream untouched."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from mission_run import run_isac   # noqa: E402

LATENCY = 0.3


def plan_t(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec - 1.0     # sim time offset 1 s (isac_common.simtime)


def read_topic(bag, topic):
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        assert conns, f'{topic} not in the bag'
        return conns[0].msgtype, [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages(connections=conns)]


@pytest.fixture(scope='module')
def walk_mission(tmp_path_factory, shared_plan_cache):
    tmp = tmp_path_factory.mktemp('walk_mission')
    params = tmp / 'params.yaml'
    # report noise 0: the reports must then equal the truth LATENCY s earlier exactly
    params.write_text(yaml.safe_dump({'planner': {'ros__parameters': {'max_outer_iterations': 1}},
                                      'isac_world': {'ros__parameters': {'report_noise_m': 0.0}}}))
    out = tmp / 'run'
    r = run_isac('mission', '--scenario', 'quick', '--scheme', 'P0', '--params', str(params), '--world', 'walk',
                 '--seed', '3', '--out', str(out), '--domain', 'auto', '--no-figures',
                 '--plan-cache', str(shared_plan_cache))
    # P0 with one iteration may miss the goal bound (exit 3: flown to the end, a verdict bound missed)
    assert r.returncode in (0, 3) and 'flight complete' in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
    return out


def test_walk_truth_is_recorded_and_moves_at_walking_speed(walk_mission):
    from isac_common.scenario import load_scenario
    from isac_common.world import build_world
    scn = load_scenario('quick')
    msgtype, msgs = read_topic(walk_mission / 'bag', '/isac/world/users')
    assert msgtype == 'isac_msgs/msg/UserPositions'
    t = np.array([plan_t(m.header.stamp) for m in msgs])
    # every 10 Hz tick of the 10 s flight, once, in order (plan time 0 included)
    assert np.allclose(t, np.arange(len(t)) / 10.0, atol=1e-9) and len(t) >= 100
    p = np.array([[[q.x, q.y] for q in m.positions] for m in msgs])
    v = np.array([[[q.x, q.y] for q in m.velocities] for m in msgs])
    assert all(list(m.user_ids) == list(range(8)) and all(m.present) for m in msgs)
    assert np.allclose(p[0], scn.users)                              # from the scenario's positions
    assert np.allclose(np.linalg.norm(v[:-1], axis=-1), 1.5, atol=1e-9)
    chord = np.linalg.norm(np.diff(p, axis=0), axis=-1) / np.diff(t)[:, None]
    assert np.all(chord <= 1.5 + 1e-6)                             # never faster than walking
    same = np.all(np.isclose(v[:-1], v[1:], atol=1e-12), axis=-1)   # no heading change in between
    assert same.mean() > 0.8 and np.allclose(chord[same], 1.5, atol=1e-6)
    # the world of the mission's seed (--seed 3 reached the world node)
    assert np.allclose(p, build_world(scn, 'walk', 3).positions(t), atol=1e-9)
    assert not np.allclose(p, build_world(scn, 'walk', 4).positions(t), atol=1e-3)
    from bag_records import custom_record
    assert custom_record(walk_mission / 'bag')['world_profile'] == 'walk'


def test_walk_reports_lag_the_truth_by_the_latency(walk_mission):
    _, truth = read_topic(walk_mission / 'bag', '/isac/world/users')
    msgtype, reports = read_topic(walk_mission / 'bag', '/isac/users')
    assert msgtype == 'isac_msgs/msg/UserReports'
    tt = np.array([plan_t(m.header.stamp) for m in truth])
    pos = np.array([[[q.x, q.y] for q in m.positions] for m in truth])

    def truth_at(t: float) -> np.ndarray:   # the recorded 10 Hz truth; before its first tick it held still
        return pos[int(np.argmin(np.abs(tt - max(t, 0.0))))]
    rx = np.array([plan_t(m.header.stamp) for m in reports])
    assert np.allclose(rx, 0.5 * np.arange(len(rx)), atol=1e-9) and len(rx) >= 20     # 2 Hz from t = 0
    lag_err, no_lag_err = [], []
    for m, t_rx in zip(reports, rx):
        assert [r.user_id for r in m.reports] == list(range(8))     # no dropout
        for r in m.reports:
            t_rep = plan_t(r.report_stamp)
            assert math.isclose(t_rep, t_rx - LATENCY, abs_tol=1e-9) and r.present
            assert np.allclose(r.covariance, 0.0)                    # noise 0 in this mission
            got = np.array([r.position.x, r.position.y])
            lag_err.append(np.linalg.norm(got - truth_at(t_rep)[r.user_id]))
            if t_rep >= 0:
                no_lag_err.append(np.linalg.norm(got - truth_at(t_rx)[r.user_id]))
    assert max(lag_err) < 1e-9                                      # exactly the truth 0.3 s before
    assert np.median(no_lag_err) > 0.4                              # 1.5 m/s x 0.3 s = 0.45 m behind now


def test_world_stream_leaves_the_plant_stream_untouched():
    """The plant's disturbances draw from default_rng(seed) as before the world existed (its flights
    stay bit-identical); building every world of that seed first changes none of its draws."""
    from isac_common.scenario import load_scenario
    from isac_common.world import build_world
    from uav_dynamics_sim.disturbances import Disturbances
    d = Disturbances(gust_std_n=2.0, odom_pos_std_m=0.1, seed=11)

    def gusts() -> np.ndarray:
        proc = d.process(3.0)
        out = []
        for _ in range(50):
            proc.step(0.001, np.zeros(3))
            out.append(proc.gust.copy())
        return np.array(out)
    before = gusts()
    for profile in ('walk', 'drive', 'churn'):
        build_world(load_scenario('quick'), profile, 11)
    assert np.array_equal(gusts(), before)
    # the reference: the OU recursion on default_rng(11) written out here
    rng, g, a = np.random.default_rng(11), np.zeros(2), math.exp(-0.001 / 2.0)
    ref = []
    for _ in range(50):
        g = a * g + 2.0 * math.sqrt(1 - a * a) * rng.standard_normal(2)
        ref.append(g.copy())
    assert np.array_equal(before, np.array(ref))
