"""The service's admission queue (no ROS): FIFO behind the solvers, busy beyond the queue, busy
for a request whose wait ran out.  The solvers are held on an event the test releases, so the
occupancy is a fact of the test, not of timing."""
import itertools
import threading

from isac_beamformer.request_queue import RequestQueue, backoff_delays, is_busy


class Recorder:
    def __init__(self) -> None:
        self.gate = threading.Event()
        self.cond = threading.Condition()
        self.started: list[int] = []
        self.finished: list[int] = []
        self.replies: dict[int, str] = {}

    def run(self, ticket) -> None:
        with self.cond:
            self.started.append(ticket.job)
            self.cond.notify_all()
        self.gate.wait(60.0)
        with self.cond:
            self.finished.append(ticket.job)
            self.cond.notify_all()

    def reply(self, ticket, message: str) -> None:
        with self.cond:
            self.replies[ticket.job] = (message, ticket.waited_s)
            self.cond.notify_all()

    def wait(self, predicate) -> None:
        with self.cond:
            assert self.cond.wait_for(predicate, 60.0), (self.started, self.finished, self.replies)


def held(queued: int, max_wait_s: float = 600.0):
    """A queue with one solver, held by job 0 (until ``rec.gate`` is set)."""
    rec = Recorder()
    q = RequestQueue(rec.run, rec.reply, concurrent=1, queued=queued, max_wait_s=max_wait_s)
    first = q.submit(0)
    rec.wait(lambda: rec.started == [0])
    return rec, q, first


def test_fifo_behind_one_solver_and_busy_beyond_the_queue():
    rec, q, first = held(3)                        # the solver holds job 0
    answers = [q.submit(i) for i in range(1, 6)]  # 3 fit in the queue, 2 do not
    assert [a.job for a in answers[:3]] == [1, 2, 3]
    assert all(isinstance(a, str) and is_busy(a) for a in answers[3:]), answers
    assert 'max_concurrent_requests = 1' in answers[3] and 'max_queued_requests = 3' in answers[3]
    assert q.state() == (1, 3)
    rec.gate.set()
    rec.wait(lambda: len(rec.finished) == 4)
    assert rec.started == [0, 1, 2, 3] and rec.finished == [0, 1, 2, 3] and not rec.replies
    assert first.number == 1 and [a.number for a in answers[:3]] == [2, 3, 4]
    # room again: admitted
    assert q.submit(9).job == 9
    rec.wait(lambda: len(rec.finished) == 5)
    q.close()


def test_two_solvers_start_in_arrival_order():
    rec = Recorder()
    q = RequestQueue(rec.run, rec.reply, concurrent=2, queued=8, max_wait_s=600.0)
    for i in range(10):
        assert not isinstance(q.submit(i), str)
    assert isinstance(q.submit(10), str)
    rec.wait(lambda: len(rec.started) == 2)
    assert sorted(rec.started) == [0, 1] and q.state() == (2, 8)
    rec.gate.set()
    rec.wait(lambda: len(rec.finished) == 10)
    # the pops are in order; two threads may record a pair of neighbours swapped, never more
    assert all(abs(job - i) <= 1 for i, job in enumerate(rec.started)), rec.started
    q.close()


def test_a_request_waiting_too_long_is_answered_busy_with_its_wait():
    rec, q, _ = held(2, max_wait_s=0.2)
    q.submit(1)
    q.submit(2)
    rec.wait(lambda: len(rec.replies) == 2)       # the watch thread answers them while 0 still runs
    assert rec.started == [0] and not rec.finished
    for job in (1, 2):
        message, waited = rec.replies[job]
        assert is_busy(message) and 'max_queue_wait_s = 0.2' in message and waited > 0.2, message
        assert f'waited {waited:.1f} s' in message
    assert q.state() == (1, 0)
    rec.gate.set()
    rec.wait(lambda: rec.finished == [0])
    q.close()


def test_close_answers_the_waiting_requests():
    rec, q, _ = held(2)
    q.submit(1)
    q.close()
    assert rec.replies[1][0] == 'shutting down'
    assert q.submit(2) == 'shutting down'
    rec.gate.set()


def test_backoff_doubles_from_one_second_to_eight():
    assert list(itertools.islice(backoff_delays(), 6)) == [1.0, 2.0, 4.0, 8.0, 8.0, 8.0]
