"""One mission seed, one independent random stream per source (``isac mission --seed N``).

Every random source of a mission draws from its own stream: a ``numpy.random.Generator`` of
``SeedSequence(seed, spawn_key=(stream id, ...))``. The ids below are fixed integers (never
``hash()``, which changes between processes), so a stream is the same in every process and run,
and adding a stream never shifts another one's numbers.

The plant's disturbances keep their historical stream, ``numpy.random.default_rng(seed)``
(``uav_dynamics_sim.disturbances``; unchanged, so a flight is bit-identical to the ones before
the named streams existed). It is the SeedSequence with an empty spawn key, which no named
stream has: no stream here repeats the plant's numbers.
"""
from __future__ import annotations

import numpy as np

# name -> stable id; append only (an id is never reused or renumbered)
STREAM_IDS: dict[str, int] = {
    'world.tracks': 1,     # isac_common.world: walk headings, drive roads and speeds, churn times
    'world.reports': 2,    # isac_common.reports: report noise and dropout (one sub-stream per receipt tick)
}
MAX_SEED = 2 ** 63 - 1     # a ROS integer parameter (int64), as the plant's seed


def _check(seed: int, name: str) -> None:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= int(seed) <= MAX_SEED:
        raise ValueError(f'seed must be an integer in 0..{MAX_SEED}, not {seed!r}')
    if name not in STREAM_IDS:
        raise ValueError(f'unknown random stream {name!r} (streams: {", ".join(STREAM_IDS)})')


def stream(seed: int, name: str, *index: int) -> np.random.Generator:
    """The generator of stream ``name`` of the mission seed ``seed``; ``index`` (non-negative
    integers) selects a sub-stream, e.g. one per report tick, so that what tick k draws does not
    depend on which ticks were drawn before it."""
    _check(seed, name)
    if any(isinstance(i, bool) or not isinstance(i, (int, np.integer)) or i < 0 for i in index):
        raise ValueError(f'stream index must be non-negative integers, not {index!r}')
    key = (STREAM_IDS[name],) + tuple(int(i) for i in index)
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=key))
