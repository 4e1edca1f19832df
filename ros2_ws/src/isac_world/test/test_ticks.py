"""The world's publishing grid (isac_world.ticks, no ROS graph): whatever the clock's samples, every
tick at or before the clock is released exactly once and in order; a jump is capped."""
import numpy as np

from isac_world.ticks import MAX_TICKS_PER_CLOCK, TickGrid, truth_ticks_through


def test_every_tick_once_in_order_whatever_the_clock_samples():
    rate = 10.0
    grid = TickGrid(truth_ticks_through(rate))
    rng = np.random.default_rng(3)
    clock = np.concatenate([[-0.3, -0.01], np.sort(rng.uniform(0.0, 5.0, 37)), [4.0, 5.0]])  # one step back
    released = [j for t in clock for j in grid.due(float(t))]
    assert released == list(range(51))        # ticks 0, 0.1, ..., 5.0 s: each once, in order
    assert list(grid.due(5.0)) == [] and list(grid.due(5.05)) == [] and list(grid.due(5.1)) == [51]


def test_a_clock_jump_releases_at_most_the_cap():
    grid = TickGrid(lambda t: int(t) + 1)
    first = grid.due(3 * MAX_TICKS_PER_CLOCK)
    assert (first.start, first.stop) == (0, MAX_TICKS_PER_CLOCK)
    second = grid.due(3 * MAX_TICKS_PER_CLOCK)
    assert (second.start, second.stop) == (MAX_TICKS_PER_CLOCK, 2 * MAX_TICKS_PER_CLOCK)
