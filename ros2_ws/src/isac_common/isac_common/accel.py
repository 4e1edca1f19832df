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


# --------------------------------------------------------------------------- BLAS threads
# OpenBLAS copies of the process (numpy and scipy each bundle one) and their (get, set) symbols.
_OPENBLAS_SYMBOLS = (('scipy_openblas_get_num_threads64_', 'scipy_openblas_set_num_threads64_'),
                     ('scipy_openblas_get_num_threads', 'scipy_openblas_set_num_threads'),
                     ('openblas_get_num_threads64_', 'openblas_set_num_threads64_'),
                     ('openblas_get_num_threads', 'openblas_set_num_threads'))


def _openblas_handles() -> list:
    """(get, set) ctypes functions of every OpenBLAS loaded in this process (Linux: from
    /proc/self/maps); empty where that cannot be found out."""
    import ctypes
    try:
        with open('/proc/self/maps') as fh:
            paths = sorted({ln.split()[-1] for ln in fh if 'openblas' in os.path.basename(ln.split()[-1]).lower()})
    except OSError:
        return []
    out = []
    for p in paths:
        try:
            lib = ctypes.CDLL(p)          # already loaded: the same handle, no second copy
        except OSError:
            continue
        for g, s in _OPENBLAS_SYMBOLS:
            if hasattr(lib, g) and hasattr(lib, s):
                get, set_ = getattr(lib, g), getattr(lib, s)
                get.restype, set_.restype = ctypes.c_int, None
                set_.argtypes = [ctypes.c_int]
                out.append((get, set_))
                break
    return out


def blas_thread_counts() -> list[int]:
    """The thread count of every OpenBLAS loaded in this process (empty without OpenBLAS)."""
    return [int(get()) for get, _set in _openblas_handles()]


class blas_threads:
    """Context manager: at most ``n`` OpenBLAS threads inside, the previous counts restored after.

    Why (measured on the project's 2-core machine, shared): OpenBLAS's worker threads busy-wait,
    so a dense SVD of a 2282 x 180 Jacobian (the 6-DoF initial fit's trust-region step, scipy
    ``least_squares`` 'trf') took 8-18 s with the default 2 threads while other processes used
    the cores, and 0.1 s with one thread.  The planner's matrices are small and the beamformer's
    worker processes already use the cores, so one thread is the faster choice.  Without OpenBLAS
    (or off Linux) it does nothing."""

    def __init__(self, n: int = 1) -> None:
        self.n = int(n)
        self._saved: list = []

    def __enter__(self) -> 'blas_threads':
        for get, set_ in _openblas_handles():
            k = int(get())
            if k > self.n:
                set_(self.n)
                self._saved.append((set_, k))
        return self

    def __exit__(self, *exc: Any) -> None:
        for set_, k in self._saved:
            set_(k)
        self._saved.clear()
