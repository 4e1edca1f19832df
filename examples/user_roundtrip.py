#!/usr/bin/env python3
"""A plain rclpy script of the kind a user writes: publish and receive every isac_msgs
type, then call a SolveBeamforming service. Run it after `source tools/env.sh`:

    python examples/user_roundtrip.py [SERVICE]   (default /isac_beamformer/solve)
"""
import sys
import time

import rclpy
from geometry_msgs.msg import Point

import isac_msgs.msg
from isac_msgs.srv import SolveBeamforming

TYPES = ['Scenario', 'SlotBeamforming', 'BeamformingSchedule', 'ControlProfile', 'Waypoints',
         'PlannerStatus', 'BeamPatternGain', 'CommRates', 'ControlInput', 'FlightStatus']


def main() -> int:
    service = sys.argv[1] if len(sys.argv) > 1 else '/isac_beamformer/solve'
    rclpy.init()
    node = rclpy.create_node('user_roundtrip')
    received = {}
    for name in TYPES:
        cls = getattr(isac_msgs.msg, name)
        node.create_subscription(cls, f'/user/{name}', lambda m, n=name: received.setdefault(n, m), 10)
    pubs = {n: node.create_publisher(getattr(isac_msgs.msg, n), f'/user/{n}', 10) for n in TYPES}
    deadline = time.time() + 20
    while len(received) < len(TYPES) and time.time() < deadline:
        for name, pub in pubs.items():
            if name not in received:
                msg = getattr(isac_msgs.msg, name)()
                msg.header.frame_id = 'map'
                pub.publish(msg)
        rclpy.spin_once(node, timeout_sec=0.1)
    for name in TYPES:
        if name in received:
            print(f'received {name}')
    client = node.create_client(SolveBeamforming, service)
    if not client.wait_for_service(timeout_sec=20):
        print(f'service {service} not available', file=sys.stderr)
        return 1
    future = client.call_async(SolveBeamforming.Request(
        positions=[Point(x=450.0, y=525.0, z=100.0), Point(x=550.0, y=525.0, z=100.0)]))
    rclpy.spin_until_future_complete(node, future, timeout_sec=60)
    resp = future.result()
    if resp is None or not resp.success:
        print(f'service failed: {resp.message if resp else "no answer"}', file=sys.stderr)
        return 1
    print(f'service answered {len(resp.slots)} slots: ' +
          ', '.join(f'{s.weighted_sum_rate:.3f}' for s in resp.slots))
    node.destroy_node()
    rclpy.shutdown()
    return 0 if len(received) == len(TYPES) else 1


if __name__ == '__main__':
    sys.exit(main())
