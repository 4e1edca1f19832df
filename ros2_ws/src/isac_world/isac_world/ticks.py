"""The world's publishing grid, without rclpy: ticks ``j`` on a fixed grid from plan time 0, each due
exactly once and in order as the clock passes it, whatever the clock's sample rate (so the bag's
world does not depend on the machine's load); a clock jump releases at most
:data:`MAX_TICKS_PER_CLOCK` ticks at once."""
from __future__ import annotations

import math
from typing import Callable

MAX_TICKS_PER_CLOCK = 10_000   # a clock jump publishes at most this many ticks of each kind at once


def truth_ticks_through(rate_hz: float) -> Callable[[float], int]:
    """The count of truth ticks ``j / rate_hz`` at or before plan time t (none before 0)."""
    return lambda t: int(math.floor(t * rate_hz + 1e-9)) + 1 if t >= 0 else 0


class TickGrid:
    """``ticks_through(t)``: how many ticks of the grid lie at or before plan time t."""

    def __init__(self, ticks_through: Callable[[float], int]) -> None:
        self.ticks_through, self.next = ticks_through, 0

    def due(self, t: float) -> range:
        """The ticks not yet released that the clock at plan time ``t`` has reached, in order."""
        last = min(self.ticks_through(t), self.next + MAX_TICKS_PER_CLOCK)
        due = range(self.next, last)
        self.next = max(self.next, last)
        return due
