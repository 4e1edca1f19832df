"""The beamformer service's queue in the real graph: 12 requests from 4 client processes against
the defaults (max_concurrent_requests 2, max_queued_requests 8).

What holds the solvers is a fact of the test, not of timing: the first two requests are solved
by worker pools (12 positions each: two chunks in 2 processes) and the test stops those worker
processes (SIGSTOP) as soon as they exist, so neither can finish while the other ten arrive; it
continues them (SIGCONT) once the two busy answers are in.  The arrival order is the test's
own: each request is sent only after the node took the previous one (its "admitted" line, or
the busy answer at the client).  The answers are ordered by the clients' receive times on the
machine's monotonic clock, which the node cannot set; which request an answer belongs to is
read from its slots' positions (each request has its own)."""
from __future__ import annotations

import json
import signal
import threading
import time

import psutil

from graph import python_cmd, ROOT
from test_beamformer_node import solve, start_beamformer

CLIENTS = 4
REQUESTS = 12
HOLDER_POSITIONS = 12   # 2 chunks of 6: a pool of 2 worker processes


def pool_workers(node_pid: int) -> list[psutil.Process]:
    """The node's solver pool processes (children of its multiprocessing forkserver)."""
    for child in psutil.Process(node_pid).children():
        if 'forkserver' in ' '.join(child.cmdline()):
            return child.children()
    return []


def wait_until(predicate, what: str, timeout: float = 120.0, poll: float = 0.02):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        assert time.monotonic() < deadline, f'{what}: not within {timeout:.0f} s'
        time.sleep(poll)


def answers(clients) -> dict[int, dict]:
    out = {}
    for c in clients:
        for line in c.output('stdout').splitlines():
            if line.startswith('answer '):
                a = json.loads(line[len('answer '):])
                out[a['id']] = a
    return out


def x_of(rid: int) -> float:
    return 400.0 + 10.0 * rid     # request rid's first position: its answer says which it is


def test_twelve_requests_two_busy_ten_solved_in_fifo_order(graph, test_node):
    from isac_beamformer.request_queue import is_busy
    bf = start_beamformer(graph)     # defaults: 2 solved at once, 8 waiting
    helper = ROOT / 'tests' / 'helpers' / 'solve_client.py'
    clients = [graph.start(f'client{k}', python_cmd(helper, f'solve_client_{k}'), stdin=True,
                           ready_nodes=[f'/solve_client_{k}']) for k in range(CLIENTS)]
    for c in clients:
        c.wait_for_output('ready', timeout=60.0)
    stopped: list[psutil.Process] = []
    try:
        for rid in range(REQUESTS):
            count = HOLDER_POSITIONS if rid < 2 else 1
            clients[rid % CLIENTS].send(f'send {rid} {count} {x_of(rid)}')
            if rid < 2:       # a holder: its pool's workers stopped as soon as they exist
                workers = wait_until(lambda: [p for p in pool_workers(bf.popen.pid) if p not in stopped]
                                     if len(pool_workers(bf.popen.pid)) >= 2 * (rid + 1) else None,
                                     f'the worker pool of request {rid}')
                for p in workers:
                    p.send_signal(signal.SIGSTOP)
                stopped += workers
            elif rid < 10:    # queued: the node says so before the next one is sent
                bf.wait_for_output(f'solve request #{rid + 1} admitted', timeout=60.0)
            else:             # beyond the queue: its busy answer arrives while the solvers are held
                wait_until(lambda: rid in answers(clients), f'the answer to request {rid}')
        got = answers(clients)
        assert sorted(got) == [10, 11], f'answered while both solvers were held: {got}'
        for rid in (10, 11):
            assert not got[rid]['success'] and is_busy(got[rid]['message']), got[rid]
            assert 'max_queued_requests = 8' in got[rid]['message'], got[rid]
        assert 'slots in' not in bf.output(), 'a request was solved while its workers were stopped'
    finally:
        for p in stopped:
            p.send_signal(signal.SIGCONT)
    wait_until(lambda: len(answers(clients)) == REQUESTS, 'the ten admitted answers', timeout=600.0, poll=0.2)
    got = answers(clients)
    for rid in range(10):
        a = got[rid]
        assert a['success'], a
        assert a['slots'] == (HOLDER_POSITIONS if rid < 2 else 1) and a['x'] == x_of(rid), a
    # FIFO behind two solvers: request i starts only after every earlier one started, so when it
    # starts at most one earlier request is still being solved (the other solver is its own).
    # Hence at most one earlier request is answered after it; LIFO or a random order breaks this.
    order = sorted(range(10), key=lambda rid: got[rid]['recv_ns'])
    for rid in range(10):
        later_earlier = [j for j in range(rid) if order.index(j) > order.index(rid)]
        assert len(later_earlier) <= 1, f'answer order {order}: {later_earlier} answered after {rid}'
    # and the busy ones were answered before any solved one
    assert max(got[r]['recv_ns'] for r in (10, 11)) < min(got[r]['recv_ns'] for r in range(10))
    # the node still serves
    r = solve(test_node, [(450.0, 525.0)])
    assert r.success and len(r.slots) == 1, r.message


def test_planner_retries_a_busy_beamformer_with_backoff_then_fails_with_the_reason(graph, test_node):
    import re
    from isac_msgs.msg import PlannerStatus
    from isac_msgs.srv import SolveBeamforming
    from std_srvs.srv import Trigger
    from geometry_msgs.msg import Point
    # one solver, one place in the queue, 2 s of waiting: the planner's calls wait their 2 s behind
    # the held request and are answered busy with their wait (the node's max_queue_wait_s path)
    bf = start_beamformer(graph, max_concurrent_requests=1, max_queued_requests=1, max_queue_wait_s=2.0)
    client = test_node.node.create_client(SolveBeamforming, '/isac_beamformer/solve')
    assert client.wait_for_service(timeout_sec=30.0)
    holder = client.call_async(SolveBeamforming.Request(
        positions=[Point(x=400.0 + 0.25 * i, y=525.0, z=100.0) for i in range(HOLDER_POSITIONS)]))
    workers = wait_until(lambda: pool_workers(bf.popen.pid) if len(pool_workers(bf.popen.pid)) >= 2 else None,
                         'the held request\'s worker pool')
    for p in workers:
        p.send_signal(signal.SIGSTOP)
    try:
        status = test_node.collect(PlannerStatus, '/isac/planner/status', qos=100)
        planner = graph.run_node('planner', 'isac_planner', 'planner', node_name='planner',
                                 params={'scenario': 'quick', 'scheme': 'P0', 'autostart': False,
                                         'call_timeout_s': 8.0},
                                 ready_nodes=['planner'], ready_services=['/planner/plan'], timeout=120.0)
        test_node.wait_for_publishers('/isac/planner/status', timeout=60.0)
        assert test_node.call(Trigger, '/planner/plan', Trigger.Request()).success
        seen = []
        failed = test_node.next(status, 120.0, 'failed status',
                                lambda m: seen.append(m) is None and m.phase == 'failed')
    finally:
        for p in workers:
            p.send_signal(signal.SIGCONT)
    retries = [m for m in seen if m.phase == 'beamforming' and m.message.startswith('beamformer busy: retry')]
    assert retries, [m.message for m in seen]
    delays = [float(re.match(r'beamformer busy: retry (\d+) in ([\d.]+) s', m.message).group(2)) for m in retries]
    assert delays == [1.0, 2.0, 4.0, 8.0, 8.0, 8.0][:len(delays)], delays     # 1 s doubling to 8 s
    assert all(re.search(r'waited [\d.]+ s in the queue, over the limit max_queue_wait_s = 2', m.message)
               for m in retries), [m.message for m in retries]
    # the deadline ends it either before a retry (gave up) or during one (timed out): both say why
    n = len(retries)
    assert (f'gave up after {n} retries' in failed.message and 'call_timeout_s = 8' in failed.message) or \
        (f'timed out (call_timeout_s) after {n} busy retries' in failed.message and 'max_queue_wait_s' in failed.message), \
        failed.message
    assert planner.returncode is None
    # the held request completes once continued, and the node serves
    done = threading.Event()
    holder.add_done_callback(lambda _f: done.set())
    assert done.wait(300.0) and holder.result().success, holder.result()
    test_node.node.destroy_client(client)
    r = solve(test_node, [(450.0, 525.0)])
    assert r.success, r.message
