"""The world node sends a tasks file's sensing-task requests (issue 26, `isac mission --tasks`): a small
graph of the world node and this test, which owns the clock (/clock, stepped one truth tick at a time,
each tick acknowledged by the node's ground truth of that tick) and a real rclpy AddSensingTask server
on isac/sensing/add_task. Each request arrives once, in the order of its at_s (the file's order among
equal times), at the first clock tick at or after its at_s (the server reads the test's clock), with the
file's fields; the node logs each answer; with the server gone, a request is given up once and the
node carries on publishing its world."""
from __future__ import annotations

import math
import threading
import time

import pytest
import yaml

TASKS = {'tasks': [
    {'task_id': 9, 'at_s': 4.0, 'points': [[500.0, 500.0]], 'gain_threshold_dbm': -40.0, 'start_s': 4.0,
     'end_s': 9.0},
    {'task_id': 2, 'at_s': 0.95, 'center': [560.0, 470.0], 'size_x_m': 40.0, 'size_y_m': 20.0,
     'grid_spacing_m': 5.0, 'gain_threshold_dbm': -40.0, 'start_s': 1.0, 'end_s': 8.0},
    {'task_id': 7, 'at_s': 2.0, 'center': [440.0, 470.0], 'size_x_m': 10.0, 'size_y_m': 8.0,
     'gain_threshold_dbm': -45.5, 'start_s': 2.5, 'end_s': 7.0},
    {'task_id': 5, 'at_s': 2.0, 'points': [[450.0, 520.0], [455.5, 525.0]], 'gain_threshold_dbm': -10.0,
     'start_s': 2.0, 'end_s': 6.0},
]}
TRUTH_HZ = 10.0
TIMEOUT_S = 1.0       # the node's task_service_timeout_s (sim time)


def test_world_node_sends_the_tasks_file_at_its_times(graph, test_node, tmp_path):
    from builtin_interfaces.msg import Time
    from isac_common.qos import qos_for
    from isac_msgs.msg import UserPositions
    from isac_msgs.srv import AddSensingTask
    from rosgraph_msgs.msg import Clock
    f = tmp_path / 'tasks.yaml'
    f.write_text(yaml.safe_dump(TASKS, sort_keys=False))
    now = {'t': -1.0}
    got: list[tuple[float, AddSensingTask.Request]] = []
    lock = threading.Lock()

    def serve(req: AddSensingTask.Request, resp: AddSensingTask.Response) -> AddSensingTask.Response:
        with lock:
            got.append((now['t'], req))
        resp.accepted = req.gain_threshold_dbm < -20.0
        resp.reason = 'accepted here' if resp.accepted else 'threshold above what any beam reaches'
        resp.first_slot = req.task_id + 10 if resp.accepted else 0
        return resp
    server = test_node.node.create_service(AddSensingTask, '/isac/sensing/add_task', serve)
    clock = test_node.publisher(Clock, '/clock', qos_for('clock'))
    truth = test_node.collect(UserPositions, '/isac/world/users', qos_for('isac/world/users'))
    world = graph.run_node('world', 'isac_world', 'world', node_name='isac_world', ready_nodes=['isac_world'],
                           ready_topics=['/isac/world/users'],
                           params={'scenario': 'quick', 'tasks_file': str(f), 'truth_rate_hz': TRUTH_HZ,
                                   'task_service_timeout_s': TIMEOUT_S})
    test_node.wait_matched(clock, 1, timeout=60.0)
    test_node.wait_for_publishers('/isac/world/users', 1, timeout=60.0)
    last_truth = {'t': -1.0}

    def tick(k: int, until=lambda: True) -> None:
        """Plan time k / TRUTH_HZ on /clock, re-sent (the clock is best effort, and a node waiting for
        its service retries on a clock) until the node published that tick's truth and ``until()``."""
        t = k / TRUTH_HZ
        now['t'] = t
        sec, ns = divmod(round((t + 1.0) * 1e9), 10 ** 9)     # plan time 0 is sim time 1 s
        deadline = time.monotonic() + 60.0
        while True:
            clock.publish(Clock(clock=Time(sec=sec, nanosec=ns)))
            try:
                while True:
                    m = truth.get(timeout=0.1)
                    last_truth['t'] = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec - 1.0
            except Exception:   # queue empty: nothing more for now
                pass
            with lock:
                ok = last_truth['t'] >= t - 1e-9 and until()
            if ok:
                return
            assert time.monotonic() < deadline, f'tick {t}: truth {last_truth["t"]}, requests {len(got)}'

    order = sorted(TASKS['tasks'], key=lambda e: e['at_s'])          # stable: 7 before 5 at 2.0 s
    sendable = [e for e in order if e['task_id'] != 9]
    for k in range(0, 36):
        t = k / TRUTH_HZ
        due = sum(1 for e in sendable if e['at_s'] <= t + 1e-12)
        tick(k, lambda: len(got) >= due)
    assert len(got) == len(sendable)
    world.wait_for_output('sensing task 5 (sent at t=2.000 s): refused: threshold above what any beam reaches', 60.0)
    test_node.node.destroy_service(server)                            # task 9 (at 4 s) finds no server
    for k in range(36, 60):
        tick(k)
    world.wait_for_output('sensing task 9', 60.0)

    # in order, each at the first tick at or after its at_s, with the file's fields
    assert [r.task_id for _, r in got] == [e['task_id'] for e in sendable] == [2, 7, 5]
    for (t_rx, r), e in zip(got, sendable):
        assert t_rx >= e['at_s'] and t_rx == pytest.approx(math.ceil(e['at_s'] * TRUTH_HZ - 1e-9) / TRUTH_HZ,
                                                           abs=1e-9), (e['task_id'], t_rx)
        assert (r.gain_threshold_dbm, r.start_s, r.end_s) == (e['gain_threshold_dbm'], e['start_s'], e['end_s'])
        if 'points' in e:
            assert [[p.x, p.y] for p in r.points] == e['points'] and r.size_x_m == r.size_y_m == 0.0
        else:
            assert [r.center.x, r.center.y] == e['center'] and not r.points
            assert (r.size_x_m, r.size_y_m) == (e['size_x_m'], e['size_y_m'])
            assert r.grid_spacing_m == e.get('grid_spacing_m', 8.0)          # the srv's default spacing
    out = world.output()
    assert 'sensing task 2 (sent at t=1.000 s): accepted, first slot 12' in out
    assert 'sensing task 7 (sent at t=2.000 s): accepted, first slot 17' in out
    # given up once (no server: not available, or a call that was never answered) and carried on
    assert sum('sensing task 9' in line for line in out.splitlines()) == 1, out[-3000:]
    assert last_truth['t'] == pytest.approx(59 / TRUTH_HZ)
