"""The one optional-numba switch of the project.

numba is an accelerator, never a requirement: every compiled kernel has a numpy reference with the
same numbers.  ``ISAC_DISABLE_NUMBA=1`` turns every kernel of every package back to numpy (tests
use it to compare both paths).  ``numba`` is the module or None, ``AVAILABLE`` says which.
"""
from __future__ import annotations

import os
from typing import Any, Callable

DISABLE_ENV = 'ISAC_DISABLE_NUMBA'

try:
    if os.environ.get(DISABLE_ENV, '') not in ('', '0'):
        raise ImportError(f'disabled by {DISABLE_ENV}')
    import numba
    AVAILABLE = True
except Exception:  # pragma: no cover - exercised only without numba
    numba = None
    AVAILABLE = False


def njit(**options: Any) -> Callable[[Callable], Callable]:
    """``numba.njit(**options)`` when numba is available, else the identity decorator."""
    if AVAILABLE:
        return numba.njit(**options)
    return lambda fn: fn


def jit_cached(fn: Callable) -> Callable:
    """``numba.njit(cache=True, nogil=True)(fn)`` (compiled code kept on disk: import ~0.3 s
    instead of seconds of compile); numba refuses caching when no writable cache location
    exists (read-only install without NUMBA_CACHE_DIR): compile in memory then.  The identity
    without numba."""
    if not AVAILABLE:
        return fn
    try:
        return numba.njit(cache=True, fastmath=False, nogil=True)(fn)
    except RuntimeError:  # pragma: no cover - depends on the file system
        return numba.njit(cache=False, fastmath=False, nogil=True)(fn)


def is_compiled(fn: Any) -> bool:
    """True when ``fn`` is a numba dispatcher (so a test can assert the compiled path ran)."""
    return AVAILABLE and hasattr(fn, 'signatures') and hasattr(fn, 'py_func')
