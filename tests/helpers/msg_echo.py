"""Test-local helper process: echoes every isac_msgs type from /harness/in/<Type> to
/harness/out/<Type>, serves isac_msgs/srv/SolveBeamforming on /harness/solve (one slot
per position, rate = x + y), and publishes a latched FlightStatus whose message is the
``greeting`` parameter (proves params-file loading)."""

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from isac_common.node_runtime import run_node
from msg_tools import ISAC_MSG_TYPES, msg_class
from isac_msgs.msg import FlightStatus, SlotBeamforming
from isac_msgs.srv import SolveBeamforming


class Echo(Node):
    def __init__(self) -> None:
        super().__init__('msg_echo')
        self.declare_parameter('greeting', 'hello')
        self._pubs = {}
        # The echo is offered transient_local: a reader that the writer matches only after the
        # echo was sent (discovery is not instantaneous) still receives it.
        kept = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
        for name in ISAC_MSG_TYPES:
            cls = msg_class(name)
            pub = self.create_publisher(cls, f'/harness/out/{name}', kept)
            self._pubs[name] = pub
            self.create_subscription(cls, f'/harness/in/{name}', pub.publish, 10)
        self.create_service(SolveBeamforming, '/harness/solve', self.solve)
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.status_pub = self.create_publisher(FlightStatus, '/harness/status', latched)
        self.status_pub.publish(FlightStatus(state='waiting', message=self.get_parameter('greeting').value))
        # 'ready' once the executor runs this node (a SIGINT right after it then meets spin,
        # not the window between construction and spin)
        self._ready_timer = self.create_timer(0.0, self._ready)

    def _ready(self) -> None:
        self._ready_timer.cancel()
        self.get_logger().info('msg_echo ready')

    def solve(self, request, response):
        if not request.positions:
            response.success = False
            response.message = 'no positions'
            return response
        for i, p in enumerate(request.positions):
            response.slots.append(SlotBeamforming(slot=i, uav_position=p, weighted_sum_rate=p.x + p.y,
                                                  status='optimal'))
        response.success = True
        response.message = f'{len(request.positions)} slots'
        return response


def main() -> None:
    # the product's node main loop: SIGINT at any point (also while the node is still being
    # built, or between the executor's checks) is a clean stop, exit 0
    run_node(Echo)


if __name__ == '__main__':
    main()
