"""The plant's flight loop without rclpy: when the flight may take its next control period
(lock-step on the slot beams, real-time pacing) and when it publishes a sample.  The node supplies
what touches the graph (publishing, the beamformer's presence) as callables.

Lock-step (``lock_step``): slot n is entered only once its beams are on ``/isac/beamforming``
(:class:`BeamGate`), so a beamformer slower than the flight delays the flight instead of leaving
a slot without beams.  Pacing (``real_time_factor``, sim seconds per wall second, 0: as fast as
possible): sim time runs against a wall-clock anchor; a rate change re-anchors at the next step
(:class:`Pacer`), so a running flight follows ``param set`` without a jump.
"""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

import numpy as np

__all__ = ['Pacer', 'BeamGate', 'sample_due', 'run_flight']


class Pacer:
    """Paces sim time at ``rate`` sim s per wall s (0: no pacing).  ``set_rate`` may be called from
    another thread; the flight picks the new rate up at its next :meth:`wait`."""

    def __init__(self, rate: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.rate = float(rate)
        self._clock, self._sleep = clock, sleep
        self._reset = threading.Event()
        self._anchor_wall, self._anchor_sim = clock(), 0.0

    def set_rate(self, rate: float) -> None:
        self.rate = float(rate)
        self._reset.set()                  # the flight re-anchors its pacing at the new rate

    def start(self, t_sim: float) -> None:
        self._anchor_wall, self._anchor_sim = self._clock(), t_sim

    def wait(self, t_sim: float) -> None:
        """After a step to sim time ``t_sim``: sleep until the wall clock has caught up with it."""
        if self._reset.is_set():
            self._reset.clear()
            self._anchor_wall, self._anchor_sim = self._clock(), t_sim
        if self.rate > 0:
            ahead = (t_sim - self._anchor_sim) / self.rate - (self._clock() - self._anchor_wall)
            if ahead > 0:
                self._sleep(ahead)


class BeamGate:
    """Lock-step: the highest slot whose beams are in, and a wait for a slot's beams."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self.released = -1

    def release(self, slot: int) -> None:
        with self._cv:
            self.released = max(self.released, int(slot))
            self._cv.notify_all()

    def wait(self, slot: int, timeout_s: float, stop: threading.Event) -> bool:
        """Block until ``slot`` is released or ``stop`` is set (True), or ``timeout_s`` wall seconds
        have passed (False; the slot is then released, so the flight flies on without its beams)."""
        deadline = time.monotonic() + timeout_s
        with self._cv:
            while self.released < slot and not stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    self.released = slot
                    return False
                self._cv.wait(min(left, 0.5))
        return True


def sample_due(steps_done: int, n_steps: int, decimation: int, slots_elapsed: float) -> bool:
    """Publish after this step: every ``decimation``-th period, the last one, and at every slot
    boundary (lock-step and the monitors need the boundaries' samples)."""
    return (steps_done % decimation == 0 or steps_done == n_steps
            or abs(slots_elapsed - round(slots_elapsed)) < 1e-9)


def run_flight(sim: Any, horizon_s: float, slot_dur: float, *, before_step: Callable[[float], None],
               publish: Callable[[], None], pacer: Pacer, stop: threading.Event, decimation: int = 1) -> bool:
    """Fly ``sim`` (a :class:`uav_dynamics_sim.plant.PlantSimulator`) for ``horizon_s`` sim seconds:
    ``before_step(t)`` at the start of each control period (flight time t: lock-step, revision
    adoption), ``publish()`` for the start state and every due sample.  True when the horizon is
    flown, False when ``stop`` ended it; FloatingPointError when the state leaves the reals."""
    n_steps = int(round(horizon_s / sim.period))
    decimation = max(1, int(decimation))
    t0 = sim.t
    pacer.start(t0)
    publish()
    for k in range(n_steps):
        if stop.is_set():
            return False
        before_step(sim.t - t0)
        sim.step()
        pacer.wait(sim.t)
        if sample_due(k + 1, n_steps, decimation, (sim.t - t0) / slot_dur):
            publish()
        if not np.all(np.isfinite(sim.x)):
            raise FloatingPointError(f'state became non-finite at t={sim.t:.2f} s')
    return True
