"""Test-local helper process: a node that publishes /isac/comm/rates at 20 Hz and a latched
FlightStatus, until it is killed (the 'other node crashes' case of the recorder tests)."""
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from isac_msgs.msg import CommRates, FlightStatus


def main() -> None:
    rclpy.init(args=sys.argv)
    node = rclpy.create_node('crashing_talker')
    rates = node.create_publisher(CommRates, '/isac/comm/rates', 10)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    status = node.create_publisher(FlightStatus, '/uav/flight_status', latched)
    status.publish(FlightStatus(state='flying', message='talker'))
    count = [0]

    def tick() -> None:
        count[0] += 1
        rates.publish(CommRates(weighted_sum_rate=float(count[0]), slot=count[0]))

    node.create_timer(0.05, tick)
    node.get_logger().info('crashing_talker ready')
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


if __name__ == '__main__':
    main()
