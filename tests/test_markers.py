"""/isac/markers: the scene markers (pure builder) and the visualiser node in a graph fed with
synthetic inputs (a target below threshold is red in the same sample). A real mission's scenes
are checked in test_mission.py, on the quick mission its tests share.

The gain over the ground is recomputed from the paper's formula (tests/helpers/scene_check.py,
its own numpy, not isac_beamformer.channel), and colours from matplotlib's colormap over the
documented fixed range."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from scene_check import MAP_TOL, by_ns, gain_eq12, random_beams, rgba, viridis  # noqa: E402


@pytest.fixture(scope='module')
def quick():
    from isac_common.scenario import load_scenario
    return load_scenario('quick')


def test_scene_positions_colours_and_grid_follow_the_state(quick):
    from isac_analysis import beam_map as bm
    from isac_bringup import markers as mk
    rng = np.random.default_rng(3)
    w, gd = random_beams(rng, quick.num_users, quick.num_antennas)
    grid = bm.scenario_grid(quick)
    th = quick.gain_thresholds_w
    gains = np.full(quick.num_targets, 2.0) * th
    gains[[4, 11]] = 0.5 * th[[4, 11]]                                  # two targets below
    roll = math.radians(12.0)
    q = np.array([math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2)])
    path = np.column_stack([np.linspace(450, 550, 1200), np.full(1200, 525.0), np.full(1200, 100.0)])
    state = mk.SceneState(stamp_ns=4_250_000_000, path_xyz=path, uav_xyz=np.array([470.0, 560.0, 100.0]),
                          uav_quat_xyzw=q, t_plan=3.25, slot=3, target_gains_w=gains, thresholds_w=th,
                          user_rates=np.linspace(0.0, 8.0, quick.num_users), beams=(w, gd))
    arr = mk.scene_markers(quick, grid, state)
    ns = by_ns(arr)
    assert all(m.header.frame_id == 'map' and m.header.stamp.sec == 4 and m.header.stamp.nanosec == 250_000_000
               for m in arr.markers)
    users = ns['users'][0]
    assert np.array_equal([[p.x, p.y] for p in users.points], quick.users)
    # rate 0 and 8 are the ends of the fixed plasma scale
    import matplotlib
    assert np.allclose(rgba(users.colors[0]), matplotlib.colormaps['plasma'](0.0), atol=1e-6)
    assert np.allclose(rgba(users.colors[-1]), matplotlib.colormaps['plasma'](1.0), atol=1e-6)
    tg = ns['targets'][0]
    assert np.array_equal([[p.x, p.y] for p in tg.points], quick.targets)
    red = [j for j, c in enumerate(tg.colors) if c.r > 0.5 and c.g < 0.5]
    green = [j for j, c in enumerate(tg.colors) if c.g > 0.5 and c.r < 0.5]
    assert red == [4, 11] and len(green) == quick.num_targets - 2
    assert ns['sensing_area'][0].color.r > 0.5 and 'BELOW' in ns['sensing_label'][0].text
    box = np.array([[p.x, p.y] for p in ns['sensing_area'][0].points])
    assert np.all(box.min(axis=0) < quick.targets.min(axis=0)) and np.all(box.max(axis=0) > quick.targets.max(axis=0))
    sg = ns['start_goal']
    assert (sg[0].pose.position.x, sg[0].pose.position.y) == tuple(quick.start)
    assert (sg[1].pose.position.x, sg[1].pose.position.y) == tuple(quick.goal)
    plan = np.array([[p.x, p.y, p.z] for p in ns['plan'][0].points])
    assert len(plan) <= mk.MAX_PATH_POINTS and np.array_equal(plan[0], path[0]) and np.array_equal(plan[-1], path[-1])
    uav = ns['uav'][0]
    o = uav.pose.orientation
    assert np.allclose([o.x, o.y, o.z, o.w], q) and 'tilt 12.0 deg' in ns['uav_label'][0].text
    # the ground grid: eq. (12) recomputed here, on the fixed colour scale
    cells = ns['beam_grid'][0]
    pts = np.array([[p.x, p.y] for p in cells.points])
    lo, hi = bm.GAIN_RANGE_DBM
    want = viridis(10 * np.log10(gain_eq12((470.0, 560.0, 100.0), w, gd, pts) * 1e3), lo, hi)
    got = np.array([rgba(c) for c in cells.colors])
    assert len(pts) == grid.shape[0] * grid.shape[1]
    assert np.allclose(got[:, :3], want[:, :3], atol=MAP_TOL)
    # the threshold contour lies where the recomputed gain crosses Theta_th
    th_dbm = 10 * math.log10(th.max() * 1e3)
    if 'beam_threshold' in ns:
        seg = np.array([[p.x, p.y] for p in ns['beam_threshold'][0].points])
        near = 10 * np.log10(gain_eq12((470.0, 560.0, 100.0), w, gd, seg) * 1e3)
        assert np.median(np.abs(near - th_dbm)) < 1.0
    labels = [m.text for m in ns['legend_labels'].values()]
    assert f'{lo:.0f} dBm' in labels and f'{hi:.0f} dBm' in labels and any('-40 dBm' in t for t in labels)


def test_scene_without_flight_data_is_grey_and_has_no_grid(quick):
    from isac_analysis import beam_map as bm
    from isac_bringup import markers as mk
    arr = mk.scene_markers(quick, bm.scenario_grid(quick), mk.SceneState())
    ns = by_ns(arr)
    assert 'beam_grid' not in ns and 'uav' not in ns and 'plan' not in ns
    assert all(abs(c.r - c.g) < 1e-6 for c in ns['targets'][0].colors)   # grey: no gain yet
    # a gain message of the wrong length (a bad sample) leaves the targets grey instead of failing
    bad = mk.SceneState(target_gains_w=np.ones(3), thresholds_w=np.ones(3))
    assert all(abs(c.r - c.g) < 1e-6 for c in by_ns(mk.scene_markers(quick, bm.scenario_grid(quick), bad))['targets'][0].colors)


def test_scene_users_at_their_true_positions_when_the_truth_is_known(quick):
    from isac_analysis import beam_map as bm
    from isac_bringup import markers as mk
    grid, M = bm.scenario_grid(quick), quick.num_users
    truth = np.asarray(quick.users, float)[:, :2] + np.c_[np.arange(M) * 3.0, -np.arange(M) * 1.5]
    present = np.ones(M, bool)
    present[2] = False
    rates = np.linspace(1.0, 8.0, M)
    ns = by_ns(mk.scene_markers(quick, grid, mk.SceneState(user_rates=rates, users_xy=truth, users_present=present)))
    users = ns['users'][0]
    assert np.array_equal([[p.x, p.y, p.z] for p in users.points], np.c_[truth, np.zeros(M)])
    labels = ns['user_labels']
    assert [(labels[i].pose.position.x, labels[i].pose.position.y) for i in range(M)] == [tuple(u) for u in truth]
    assert labels[2].text == 'u2 (out)' and labels[3].text == f'u3 {rates[3]:.2f}'
    grey = rgba(users.colors[2])
    assert abs(grey[0] - grey[1]) < 1e-6 and abs(grey[1] - grey[2]) < 1e-6             # out of the service
    import matplotlib
    assert np.allclose(rgba(users.colors[-1]), matplotlib.colormaps['plasma'](1.0), atol=1e-6)
    # truth that does not fit the scenario (wrong count, NaN): the scenario's positions
    for bad in (truth[:-1], np.where(np.arange(M)[:, None] == 0, np.nan, truth)):
        ns = by_ns(mk.scene_markers(quick, grid, mk.SceneState(users_xy=bad)))
        assert np.array_equal([[p.x, p.y] for p in ns['users'][0].points], quick.users)


# --------------------------------------------------------------------------- visualiser node
def _stamp(t_plan):
    from builtin_interfaces.msg import Time
    from isac_common.simtime import stamp_ns
    ns = stamp_ns(t_plan)
    return Time(sec=ns // 10**9, nanosec=ns % 10**9)


def test_visualizer_node_draws_each_sample_with_its_gains(graph, test_node, quick):
    """Synthetic beams, odometry and gain samples into a running visualiser: the scene of each
    sample has that sample's stamp, its red/green targets and its eq. (12) grid; malformed beams
    are ignored and the node keeps running (clean exit checked by the fixture)."""
    from isac_analysis import beam_map as bm
    from isac_common import topics
    from isac_common.qos import LATCHED_QOS, STREAM_QOS
    from isac_msgs.msg import BeamPatternGain, SlotBeamforming
    from nav_msgs.msg import Odometry, Path
    from geometry_msgs.msg import PoseStamped
    from visualization_msgs.msg import MarkerArray
    graph.run_node('visualizer', 'isac_bringup', 'visualizer', params={'scenario': 'quick'},
                   node_name='visualizer', ready_nodes=['visualizer'], ready_topics=[topics.MARKERS], timeout=60.0)
    arrays = test_node.collect(MarkerArray, topics.MARKERS, LATCHED_QOS)
    first = test_node.next(arrays, 30.0, 'the latched initial scene')
    assert 'users' in by_ns(first) and 'beam_grid' not in by_ns(first)
    pubs = {
        'path': test_node.publisher(Path, topics.PLAN_PATH, LATCHED_QOS),
        'odom': test_node.publisher(Odometry, topics.ODOMETRY, STREAM_QOS),
        'beams': test_node.publisher(SlotBeamforming, topics.BEAMFORMING, STREAM_QOS),
        'gain': test_node.publisher(BeamPatternGain, topics.BEAM_PATTERN_GAIN, STREAM_QOS),
    }
    try:
        for name, pub in pubs.items():
            test_node.wait_for_subscribers(pub.topic_name, 1, timeout=30.0)
        path = Path()
        path.header.frame_id = 'map'
        for x in np.linspace(450.0, 550.0, 50):
            ps = PoseStamped()
            ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = float(x), 525.0, 100.0
            path.poses.append(ps)
        pubs['path'].publish(path)
        planned = test_node.next(arrays, 30.0, 'the scene with the plan', lambda a: 'plan' in by_ns(a))
        assert [p.x for p in by_ns(planned)['plan'][0].points] == pytest.approx(np.linspace(450.0, 550.0, 50))

        rng = np.random.default_rng(7)
        th = quick.gain_thresholds_w

        def beams_msg(slot, w, gd):
            m = SlotBeamforming(slot=slot, num_antennas=quick.num_antennas, num_users=quick.num_users)
            m.w_real, m.w_imag = w.real.ravel().tolist(), w.imag.ravel().tolist()
            m.gd_real, m.gd_imag = gd.real.ravel().tolist(), gd.imag.ravel().tolist()
            return m

        def sample(slot, t, xy, gains):
            odo = Odometry()
            odo.header.stamp = _stamp(t)
            odo.header.frame_id = 'map'
            odo.pose.pose.position.x, odo.pose.pose.position.y, odo.pose.pose.position.z = xy[0], xy[1], 100.0
            odo.pose.pose.orientation.w = 1.0
            pubs['odom'].publish(odo)
            g = BeamPatternGain(slot=slot, gains_w=gains.tolist(), thresholds_w=th.tolist())
            g.header.stamp = _stamp(t)
            g.uav_position.x, g.uav_position.y, g.uav_position.z = xy[0], xy[1], 100.0
            pubs['gain'].publish(g)
            return g

        def scene_of(g):
            want = (g.header.stamp.sec, g.header.stamp.nanosec)
            return test_node.next(arrays, 30.0, f'the scene of slot {g.slot}', lambda a: a.markers and (
                a.markers[0].header.stamp.sec, a.markers[0].header.stamp.nanosec) == want and 'beam_grid' in by_ns(a))

        def check(arr, g, w, gd, below):
            ns = by_ns(arr)
            cols = ns['targets'][0].colors
            assert [j for j, c in enumerate(cols) if c.r > 0.5 and c.g < 0.5] == below
            assert ns['uav'][0].pose.position.x == g.uav_position.x and ns['uav'][0].pose.position.y == g.uav_position.y
            cells = ns['beam_grid'][0]
            pts = np.array([[p.x, p.y] for p in cells.points])
            dbm = 10 * np.log10(gain_eq12((g.uav_position.x, g.uav_position.y, 100.0), w, gd, pts) * 1e3)
            want = viridis(dbm, *bm.GAIN_RANGE_DBM)
            assert np.allclose(np.array([rgba(c) for c in cells.colors])[:, :3], want[:, :3], atol=MAP_TOL)

        w2, gd2 = random_beams(rng, quick.num_users, quick.num_antennas)
        pubs['beams'].publish(beams_msg(2, w2, gd2))
        gains = 2.0 * th
        gains[5] = 0.4 * th[5]
        g = sample(2, 2.3, (480.0, 540.0), gains)
        arr = scene_of(g)
        check(arr, g, w2, gd2, below=[5])
        assert by_ns(arr)['sensing_area'][0].color.r > 0.5

        bad = beams_msg(3, w2, gd2)
        bad.w_real = bad.w_real[:-1]                              # malformed: the node must survive
        pubs['beams'].publish(bad)
        w3, gd3 = random_beams(rng, quick.num_users, quick.num_antennas)
        pubs['beams'].publish(beams_msg(3, w3, gd3))
        g = sample(3, 3.1, (500.0, 530.0), 3.0 * th)
        arr = scene_of(g)
        check(arr, g, w3, gd3, below=[])
        assert by_ns(arr)['sensing_area'][0].color.g > 0.5
    finally:
        for pub in pubs.values():
            test_node.node.destroy_publisher(pub)


# --------------------------------------------------------------------------- a real mission
