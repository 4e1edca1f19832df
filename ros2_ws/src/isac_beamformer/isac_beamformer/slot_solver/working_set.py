"""The working set of slot-mode gain constraints (12): (point, target) pairs imposed in the conic
problems, refined after every solve until (12) holds at every grid point of the slot."""
from __future__ import annotations

import numpy as np

from .geometry import _grid_ratios, _Slot


def _refine_working_set(sl: _Slot, S: np.ndarray, tol: float, level: float = 1.0) -> list:
    """Add, for every target whose gain falls below (1 - tol) level on the path, its most violated
    grid point (if not yet in the working set).  Returns the added pairs."""
    r = _grid_ratios(sl, S)
    have = set(sl.ws)
    added = []
    for j in range(r.shape[1]):
        k = int(np.argmin(r[:, j]))
        if r[k, j] < (1.0 - tol) * level and (k, j) not in have:
            added.append((k, j))
    sl.ws = sorted(have | set(added))
    return added


def _bucket(n: int) -> int:
    """Padded working-set size (a few problem shapes, each compiled once by cvxpy)."""
    b = 8
    while b < n:
        b *= 2
    return b
