"""The beamformer service's admission: at most ``concurrent`` requests solved at once, at most
``queued`` more waiting in FIFO order of arrival, "busy" at once beyond that, and "busy" for a
request that waited longer than ``max_wait_s`` (with the wait it had).  No rclpy here: the node
hands in a ``run(job)`` and a ``reply(job, message)`` and answers its callers from them.

The solver threads are this module's own (``concurrent`` of them), not the executor's: a waiting
request holds no executor thread, so the node answers (busy replies, its flight topics) while
every solver is taken and the queue is full.

The busy message starts with :data:`BUSY`: it is the contract a client recognises (the planner
retries on it with :func:`backoff_delays`).
"""
from __future__ import annotations

import collections
import itertools
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

__all__ = ['BUSY', 'MAX_CONCURRENT', 'is_busy', 'check_service_limits', 'Ticket', 'RequestQueue', 'backoff_delays']

BUSY = 'busy'
MAX_CONCURRENT = 3   # solver threads at most (max_concurrent_requests): each runs `workers` processes


def check_service_limits(concurrent: int, queued: int, max_wait_s: float, max_request_s: float) -> None:
    """ValueError naming the first of the service's concurrency parameters that cannot work (the
    node at start, ``isac mission`` before it starts anything)."""
    def number(v: object) -> bool:
        return isinstance(v, (int, float)) and not isinstance(v, bool) and v == v and abs(v) != float('inf')
    if not (isinstance(concurrent, int) and not isinstance(concurrent, bool) and 1 <= concurrent <= MAX_CONCURRENT):
        raise ValueError(f'max_concurrent_requests must be an integer in 1..{MAX_CONCURRENT}, not {concurrent!r}')
    if not (isinstance(queued, int) and not isinstance(queued, bool) and 0 <= queued <= 1024):
        raise ValueError(f'max_queued_requests must be an integer in 0..1024, not {queued!r}')
    for name, v in (('max_queue_wait_s', max_wait_s), ('max_request_s', max_request_s)):
        if not (number(v) and v > 0):
            raise ValueError(f'{name} must be a finite number > 0, not {v!r}')


def is_busy(message: str) -> bool:
    """True if a SolveBeamforming answer's message is a "busy" refusal (retry later)."""
    return message.startswith(BUSY + ':')


@dataclass
class Ticket:
    """One admitted request: its arrival number (1, 2, ... since the node started) and time."""
    number: int
    job: Any
    arrived: float
    started: float = field(default=float('nan'))

    @property
    def waited_s(self) -> float:
        return self.started - self.arrived


class RequestQueue:
    """FIFO admission in front of ``concurrent`` solver threads.

    ``submit(job)`` returns the request's :class:`Ticket` (queued or started) or a busy message
    (the queue is full; nothing is kept).  A queued ticket is started in arrival order by the
    first free solver thread (``run(ticket)``); one that waited longer than ``max_wait_s`` is
    given ``reply(ticket, busy message)`` instead (at the moment its wait runs out, by the
    watch thread).  ``close()`` answers every waiting ticket with ``reply(ticket, 'shutting
    down')`` and stops the threads once their current request is over."""

    def __init__(self, run: Callable[[Ticket], None], reply: Callable[[Ticket, str], None], *,
                 concurrent: int, queued: int, max_wait_s: float,
                 clock: Callable[[], float] = time.monotonic) -> None:
        if concurrent < 1 or queued < 0 or not max_wait_s > 0:
            raise ValueError('concurrent >= 1, queued >= 0 and max_wait_s > 0 are needed')
        self.run, self.reply, self.clock = run, reply, clock
        self.concurrent, self.queued, self.max_wait_s = concurrent, queued, max_wait_s
        self.waiting: collections.deque[Ticket] = collections.deque()
        self.running = 0
        self.closed = False
        self.numbers = itertools.count(1)
        self.cond = threading.Condition()
        self.threads = [threading.Thread(target=self._solver, name=f'solver-{i}', daemon=True)
                        for i in range(concurrent)]
        self.threads.append(threading.Thread(target=self._watch, name='queue-watch', daemon=True))
        for t in self.threads:
            t.start()

    def submit(self, job: Any) -> Ticket | str:
        with self.cond:
            if self.closed:
                return 'shutting down'
            number = next(self.numbers)
            if self.running + len(self.waiting) >= self.concurrent + self.queued:
                return (f'{BUSY}: request #{number} refused: {self.running} requests are being solved '
                        f'(limit max_concurrent_requests = {self.concurrent}) and {len(self.waiting)} are '
                        f'waiting (limit max_queued_requests = {self.queued}); try again later')
            ticket = Ticket(number, job, self.clock())
            self.waiting.append(ticket)
            self.cond.notify_all()
            return ticket

    def state(self) -> tuple[int, int]:
        """(requests being solved, requests waiting)."""
        with self.cond:
            return self.running, len(self.waiting)

    def close(self) -> None:
        with self.cond:
            self.closed = True
            left, self.waiting = list(self.waiting), collections.deque()
            self.cond.notify_all()
        for t in left:
            self.reply(t, 'shutting down')

    def _expired(self, now: float) -> list[Ticket]:
        """Pop the waiting tickets whose wait ran out (the oldest first: one max_wait_s for all,
        so they expire in arrival order).  Called with the lock held."""
        out = []
        while self.waiting and now - self.waiting[0].arrived > self.max_wait_s:
            t = self.waiting.popleft()
            t.started = now
            out.append(t)
        return out

    def _expire(self, tickets: list[Ticket]) -> None:
        for t in tickets:
            self.reply(t, f'{BUSY}: request #{t.number} waited {t.waited_s:.1f} s in the queue, over the '
                          f'limit max_queue_wait_s = {self.max_wait_s:g}; try again later')

    def _solver(self) -> None:
        while True:
            with self.cond:
                while not self.waiting and not self.closed:
                    self.cond.wait()
                if self.closed:
                    return
                now = self.clock()
                expired = self._expired(now)
                ticket = self.waiting.popleft() if self.waiting else None
                if ticket is not None:
                    ticket.started = now
                    self.running += 1
            self._expire(expired)
            if ticket is None:
                continue
            try:
                self.run(ticket)
            finally:
                with self.cond:
                    self.running -= 1
                    self.cond.notify_all()

    def _watch(self) -> None:
        while True:
            with self.cond:
                if self.closed:
                    return
                if self.waiting:
                    self.cond.wait(max(self.waiting[0].arrived + self.max_wait_s - self.clock(), 0.0) + 1e-3)
                else:
                    self.cond.wait()
                expired = self._expired(self.clock())
            self._expire(expired)


def backoff_delays(first_s: float = 1.0, cap_s: float = 8.0) -> Iterator[float]:
    """Waits between retries of a busy request: ``first_s``, doubling, at most ``cap_s``
    (1, 2, 4, 8, 8, ...); the caller stops at its own deadline."""
    delay = first_s
    while True:
        yield delay
        delay = min(delay * 2.0, cap_s)
