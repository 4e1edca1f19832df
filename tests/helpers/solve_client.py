"""Test-local helper process: a client of /isac_beamformer/solve driven from stdin.

``send ID COUNT X`` sends a request of COUNT positions (X, 525), (X + 0.25, 525), ... without
waiting for its answer (several may be outstanding); each answer is printed as one JSON line
``answer {"id", "recv_ns", "success", "message", "slots", "x"}`` where ``recv_ns`` is this
process's CLOCK_MONOTONIC when the answer arrived (one clock for every process of the machine,
so answers of several clients can be ordered) and ``x`` the first slot's position (which request
the answer is for).  Prints ``ready`` once the service is discovered."""
import json
import sys
import threading
import time

import rclpy
from geometry_msgs.msg import Point
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from isac_common import topics
from isac_msgs.srv import SolveBeamforming


def main() -> None:
    rclpy.init(args=sys.argv)
    node = rclpy.create_node(sys.argv[1] if len(sys.argv) > 1 else 'solve_client')
    client = node.create_client(SolveBeamforming, topics.SOLVE_BEAMFORMING)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    lock = threading.Lock()

    def emit(line: str) -> None:
        with lock:
            print(line, flush=True)

    def answered(rid: int, future) -> None:
        resp = future.result()
        emit('answer ' + json.dumps(dict(
            id=rid, recv_ns=time.monotonic_ns(), success=bool(resp.success), message=resp.message,
            slots=len(resp.slots), x=resp.slots[0].uav_position.x if resp.slots else None)))

    def commands() -> None:
        while not client.wait_for_service(timeout_sec=1.0):
            pass
        emit('ready')
        for line in sys.stdin:
            word, rid, count, x = line.split()
            req = SolveBeamforming.Request(positions=[Point(x=float(x) + 0.25 * i, y=525.0, z=100.0)
                                                      for i in range(int(count))])
            future = client.call_async(req)
            future.add_done_callback(lambda f, rid=int(rid): answered(rid, f))
            emit(f'sent {rid}')
        executor.wake()

    threading.Thread(target=commands, daemon=True).start()
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
