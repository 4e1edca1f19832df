"""The live view's plain modules (no ROS graph): what each input message turns into, the stamps,
the scene throttle, bad inputs, and the bounded outbox's drop count."""
from __future__ import annotations

import math
from types import SimpleNamespace as NS

import pytest

from isac_common import topics
from isac_live.conversions import LiveView, margins_db, ros2_schema, sensing_margin
from isac_live.server import Outbox


def _stamp(t_sim: float) -> NS:
    ns = int(round(t_sim * 1e9))
    return NS(sec=ns // 10**9, nanosec=ns % 10**9)


def _odom(t_sim: float, x: float = 400.0, q=(0.0, 0.0, 0.0, 1.0)) -> NS:
    return NS(header=NS(stamp=_stamp(t_sim), frame_id='map'), child_frame_id='base_link',
              pose=NS(pose=NS(position=NS(x=x, y=500.0, z=100.0), orientation=NS(x=q[0], y=q[1], z=q[2], w=q[3]))))


def _scenario() -> NS:
    pt = lambda x, y: NS(x=x, y=y, z=0.0)   # noqa: E731
    return NS(header=NS(stamp=_stamp(0.0)), altitude=100.0, users=[pt(370, 400), pt(380, 345)],
              targets=[pt(460, 590), pt(476, 590), pt(492, 590)], gain_thresholds_w=[1e-6] * 3,
              start=pt(300, 500), goal=pt(700, 500))


def _status(phase: str = 'trajectory') -> NS:
    return NS(scheme='P2', phase=phase, outer_iteration=1, inner_iteration=3, avg_rate=4.2, penalty=10.0,
              max_constraint_violation=0.1, elapsed_s=2.5, converged=False, revision=0)


def test_planner_progress_is_stamped_at_the_clock_start_until_the_clock_runs():
    view = LiveView()
    (channel, first), = view.on_message(topics.PLANNER_STATUS, _status())
    assert channel == topics.LIVE_PLANNER_PROGRESS
    assert first['header']['stamp'] == {'sec': 1, 'nsec': 0}          # sim 1.0 s = plan time 0
    assert first['avg_rate'] == 4.2 and first['phase'] == 'trajectory'
    assert view.on_message(topics.CLOCK, NS(clock=_stamp(3.25))) == []
    (_, later), = view.on_message(topics.PLANNER_STATUS, _status('done'))
    assert later['header']['stamp'] == {'sec': 3, 'nsec': 250_000_000}


def test_odometry_gives_a_transform_each_sample_and_a_scene_every_period():
    view = LiveView(scene_period_s=0.1)
    assert view.on_message(topics.SCENARIO, _scenario())[0][0] == topics.LIVE_SCENE
    out = [view.on_message(topics.ODOMETRY, _odom(1.0 + 0.01 * k, x=400.0 + k)) for k in range(31)]
    assert all(o[0][0] == topics.LIVE_TF for o in out)
    scenes = [k for k, o in enumerate(out) if any(c == topics.LIVE_SCENE for c, _ in o)]
    assert scenes == [0, 10, 20, 30]                     # every 0.1 s of sim time
    assert [p[0] for p in view.flown] == [400.0, 410.0, 420.0, 430.0]
    tf = out[5][0][1]
    assert tf.encode() != out[6][0][1].encode()          # the pose moved


def test_bad_odometry_and_paths_are_refused_and_the_state_kept():
    view = LiveView()
    view.on_message(topics.ODOMETRY, _odom(1.0))
    with pytest.raises(ValueError):
        view.on_message(topics.ODOMETRY, _odom(1.01, x=math.nan))
    with pytest.raises(ValueError):
        view.on_message(topics.ODOMETRY, _odom(1.02, q=(0.0, 0.0, 0.0, 2.0)))
    with pytest.raises(ValueError):
        view.on_message(topics.PLAN_PATH, NS(header=NS(stamp=_stamp(0.0)), poses=[]))
    assert view.uav_xyz[0] == 400.0


def test_sensing_margin_sample():
    gain = NS(header=NS(stamp=_stamp(2.5)), slot=1, gains_w=[2e-6, 1e-6, 0.5e-6], thresholds_w=[1e-6] * 3,
              min_margin_db=-3.0103, violated=True)
    s = sensing_margin(gain)
    assert s['t_plan'] == pytest.approx(1.5) and s['header']['stamp'] == {'sec': 2, 'nsec': 500_000_000}
    assert s['margins_db'] == pytest.approx([3.0103, 0.0, -3.0103], abs=1e-4)
    assert margins_db([0.0], [1e-6])[0] < -1000            # a zero gain is a very negative margin, not an error


def test_ros2_schema_is_the_full_definition():
    s = ros2_schema('nav_msgs/msg/Odometry')
    text = s.data.decode()
    assert s.encoding == 'ros2msg' and s.name == 'nav_msgs/msg/Odometry'
    assert text.startswith('std_msgs/Header header') and 'MSG: builtin_interfaces/Time' in text


def test_outbox_drops_the_oldest_and_counts():
    box = Outbox(depth=3)
    for k in range(5):
        box.put(k)
    assert box.dropped == 2
    assert box.take(timeout=0.0) == [2, 3, 4]
    assert box.take(timeout=0.0) == []
