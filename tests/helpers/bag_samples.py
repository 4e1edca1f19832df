"""Test-local helpers for the recorder tests: one filled sample of every mission topic
(all isac_msgs types plus nav_msgs/Odometry, nav_msgs/Path, rosgraph_msgs/Clock), and a
field-by-field comparison of an rclpy message with a message decoded from a bag by any
decoder (rosbags, mcap_ros2) that exposes fields as attributes."""
from __future__ import annotations

import math
import random
from typing import Any

from msg_tools import fill, msg_class

# topic -> isac_msgs type name (the contract table of isac_common.topics)
ISAC_TOPICS: dict[str, str] = {
    '/isac/scenario': 'Scenario',
    '/isac/planner/status': 'PlannerStatus',
    '/isac/plan/control_profile': 'ControlProfile',
    '/isac/plan/waypoints': 'Waypoints',
    '/isac/plan/beamforming': 'BeamformingSchedule',
    '/uav/control': 'ControlInput',
    '/uav/flight_status': 'FlightStatus',
    '/isac/beamforming': 'SlotBeamforming',
    '/isac/sensing/beam_pattern_gain': 'BeamPatternGain',
    '/isac/comm/rates': 'CommRates',
}
LATCHED = {'/isac/scenario', '/isac/plan/control_profile', '/isac/plan/waypoints',
           '/isac/plan/beamforming', '/isac/plan/path', '/uav/flight_status'}


def odometry(rng: random.Random) -> Any:
    """nav_msgs/Odometry with every field set (``fill`` does not do fixed arrays)."""
    from nav_msgs.msg import Odometry
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = rng.randint(0, 2**30), rng.randint(0, 10**9 - 1)
    msg.header.frame_id, msg.child_frame_id = 'map', 'base_link'
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z = (rng.uniform(-1e3, 1e3) for _ in range(3))
    q.x, q.y, q.z = (rng.uniform(-1, 1) for _ in range(3))
    q.w = math.sqrt(max(0.0, 1 - q.x**2 - q.y**2 - q.z**2)) if q.x**2 + q.y**2 + q.z**2 < 1 else 0.0
    msg.pose.covariance = [rng.uniform(-1, 1) for _ in range(36)]
    for v in (msg.twist.twist.linear, msg.twist.twist.angular):
        v.x, v.y, v.z = (rng.uniform(-50, 50) for _ in range(3))
    msg.twist.covariance = [rng.uniform(-1, 1) for _ in range(36)]
    return msg


def samples(seed: int) -> dict[str, tuple[str, Any]]:
    """topic -> (ROS type 'pkg/msg/Name', filled rclpy message)."""
    from nav_msgs.msg import Path
    from rosgraph_msgs.msg import Clock
    rng = random.Random(seed)
    out = {topic: (f'isac_msgs/msg/{name}', fill(msg_class(name)(), rng)) for topic, name in ISAC_TOPICS.items()}
    out['/isac/plan/path'] = ('nav_msgs/msg/Path', fill(Path(), rng))
    out['/uav/odometry'] = ('nav_msgs/msg/Odometry', odometry(rng))
    out['/clock'] = ('rosgraph_msgs/msg/Clock', fill(Clock(), rng))
    return out


def assert_same(sent: Any, decoded: Any, path: str = 'msg') -> None:
    """Every field of the rclpy message ``sent`` equals the decoded one (floats exactly)."""
    if hasattr(sent, 'get_fields_and_field_types'):
        for name in sent.get_fields_and_field_types():
            assert hasattr(decoded, name), f'{path}.{name} missing in decoded message'
            assert_same(getattr(sent, name), getattr(decoded, name), f'{path}.{name}')
        return
    if isinstance(sent, (str, bytes, bool, int, float)):
        if isinstance(sent, float):
            assert float(decoded) == sent, f'{path}: {decoded!r} != {sent!r}'
        else:
            assert decoded == sent, f'{path}: {decoded!r} != {sent!r}'
        return
    sent_list, dec_list = list(sent), list(decoded)  # array.array, numpy arrays, lists
    assert len(dec_list) == len(sent_list), f'{path}: length {len(dec_list)} != {len(sent_list)}'
    for i, (a, b) in enumerate(zip(sent_list, dec_list)):
        assert_same(a, b, f'{path}[{i}]')
