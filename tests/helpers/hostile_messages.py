"""Test-local: hostile mission messages (NaN fields, wrong sizes, slots and sizes over the
limits) and a wait until a publisher has matched given nodes' readers."""
from __future__ import annotations

import time

import numpy as np


def slot_msg(scn, slot, **change):
    from isac_msgs.msg import SlotBeamforming
    n, m = scn.num_antennas, scn.num_users
    msg = SlotBeamforming(slot=slot, num_antennas=n, num_users=m, w_real=[0.01] * (m * n),
                          w_imag=[0.0] * (m * n), gd_real=list(np.eye(n).ravel() * 0.01),
                          gd_imag=[0.0] * (n * n), status='optimal')
    msg.slot_start_s = slot * scn.slot_duration_s
    msg.slot_end_s = (slot + 1) * scn.slot_duration_s
    for k, v in change.items():
        setattr(msg, k, v)
    return msg


def hostile_beams(scn):
    n, m = scn.num_antennas, scn.num_users
    return [
        slot_msg(scn, 0, w_real=[float('nan')] * (m * n)),          # NaN
        slot_msg(scn, 0, gd_real=[0.0] * 3),                        # wrong array length
        slot_msg(scn, 0, num_antennas=n + 1),                       # wrong N for the scenario
        slot_msg(scn, 4_000_000_000),                               # a slot the scenario has not
        slot_msg(scn, 0, num_antennas=100_000, num_users=100_000),  # sizes over the limits
    ]


def odometry(t_plan, x, y, nanosec=None):
    from nav_msgs.msg import Odometry
    msg = Odometry()
    ns = int(round((t_plan + 1.0) * 1e9))
    msg.header.stamp.sec, msg.header.stamp.nanosec = ns // 10**9, ns % 10**9
    if nanosec is not None:
        msg.header.stamp.nanosec = nanosec
    msg.header.frame_id = 'map'
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = x, y, 100.0
    return msg


def wait_matched(test_node, pub, topic, nodes, timeout=600.0, proc=None):
    """Wait until each of ``nodes`` subscribes ``topic`` and ``pub`` has matched them all."""
    deadline = time.monotonic() + timeout
    while True:
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f'mission exited with {proc.returncode} before {topic} was matched:\n'
                                 f'{out[-2000:]}{err[-2000:]}')
        infos = test_node.node.get_subscriptions_info_by_topic(topic)
        have = {i.node_name for i in infos}
        if nodes <= have and pub.get_subscription_count() >= len(infos):
            return
        assert time.monotonic() < deadline, f'{topic}: subscribers {sorted(have)}, expected {sorted(nodes)}'
        time.sleep(0.1)
