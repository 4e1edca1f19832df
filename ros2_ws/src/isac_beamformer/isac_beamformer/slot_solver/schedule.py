"""Every slot of a schedule: :func:`solve_schedule` over worker processes, the pool kept across calls."""
from __future__ import annotations

import multiprocessing as mp
import os
import time
from typing import Any, Sequence

import numpy as np

from isac_common.accel import blas_threads
from isac_common.scenario import Scenario

from .geometry import _slot
from .options import SolverOptions
from .result import _result, SlotResult
from .solve import solve_slot


def _solve_chunk(args: tuple) -> list[SlotResult]:
    """Worker: solve a contiguous chunk of slots, chaining warm starts inside the chunk."""
    scn, positions, warms, opts, chain = args
    out: list[SlotResult] = []
    prev: SlotResult | None = None
    for p, w in zip(positions, warms):
        ws = w if w is not None else (prev if chain and prev is not None and prev.ok else None)
        try:
            res = solve_slot(scn, p, warm_start=ws, options=opts)
        except Exception as exc:  # keep the schedule going; the slot reports the error
            sl = _slot(scn, p, opts.objective_points, opts.ws_seed)
            M, N = sl.num_users, sl.h.shape[1]
            res = _result(sl, np.zeros((M, N), complex), np.zeros((N, N), complex), status='error',
                          message=f'{type(exc).__name__}: {exc}', sca_iterations=0, solve_time_s=0.0)
        out.append(res)
        prev = res
    return out


class SolveCancelled(RuntimeError):
    """``solve_schedule`` stopped because its ``should_stop`` said so (deadline, shutdown)."""


def _start_method() -> str:
    # not 'fork': a parent that already ran Clarabel/BLAS holds thread pools whose locks a forked
    # child inherits (measured: the workers hung).  forkserver forks from a clean server.
    return 'forkserver' if 'forkserver' in mp.get_all_start_methods() else 'spawn'


def _context() -> Any:
    """The multiprocessing context of the worker pools.  The fork server imports the solver once
    (cvxpy, numba, scipy: ~1.6 s CPU) and every worker forks from it with those modules loaded, where
    each worker imported them again before (measured: a 2-worker pool's CPU 7.1 -> 5.8 s, the same
    results; docs/BENCHMARKS.md).  The preload list counts only before this process's fork server
    starts; it runs nothing (imports only: no solve, no thread pool of Clarabel)."""
    ctx = mp.get_context(_start_method())
    if ctx.get_start_method() == 'forkserver':
        ctx.set_forkserver_preload(['__main__', 'isac_beamformer.slot_solver'])
    return ctx


class SolverPool:
    """Worker processes for :func:`solve_schedule` kept across calls (a new pool costs ~3 s wall and
    ~1.5 s CPU of imports per worker before its first job: measured in docs/BENCHMARKS.md).

    Created lazily on the first parallel call, in this process (a copy inherited by a fork is not
    used: it is re-created there); :meth:`shutdown` closes it (workers joined, no process left) and
    a cancelled call terminates it (the next call starts a new one).  One caller at a time: the pool
    is not shared between concurrent solves (the beamformer node's concurrent requests keep their
    own per-call pools).  Results do not depend on it: the chunks are the same."""

    def __init__(self, workers: int = 2) -> None:
        self.workers = max(1, int(workers))
        self._pool: Any = None
        self._pid = -1
        self.starts = 0                  # pools started over this object's life

    def get(self) -> Any:
        """The live multiprocessing pool (started if needed)."""
        if self._pool is None or self._pid != os.getpid():
            self._pool = _context().Pool(self.workers, initializer=_worker_init)
            self._pid = os.getpid()
            self.starts += 1
        return self._pool

    @property
    def alive(self) -> bool:
        return self._pool is not None and self._pid == os.getpid()

    def pids(self) -> list[int]:
        """Process ids of the pool's current worker processes (empty when not started)."""
        if not self.alive:
            return []
        return [p.pid for p in self._pool._pool if p.pid is not None]

    def terminate(self) -> None:
        """Stop the workers now (a cancelled solve); the next call starts a new pool."""
        if self.alive:
            self._pool.terminate()
            self._pool.join()
        self._pool = None

    def shutdown(self) -> None:
        """Close the pool and wait for its workers to exit."""
        if self.alive:
            self._pool.close()
            self._pool.join()
        self._pool = None

    def __enter__(self) -> 'SolverPool':
        return self

    def __exit__(self, *exc: Any) -> None:
        self.shutdown()


_SHARED_POOLS: dict = {}


def shared_pool(workers: int = 2) -> SolverPool:
    """The process-wide :class:`SolverPool` of ``workers`` workers (one per size; shut down at exit,
    or by :func:`shutdown_shared_pools`)."""
    workers = max(1, int(workers))
    if not _SHARED_POOLS:
        import atexit
        atexit.register(shutdown_shared_pools)
    if workers not in _SHARED_POOLS:
        _SHARED_POOLS[workers] = SolverPool(workers)
    return _SHARED_POOLS[workers]


def shutdown_shared_pools() -> None:
    """Shut every shared pool down (idempotent)."""
    for pool in list(_SHARED_POOLS.values()):
        pool.shutdown()


def solve_schedule(scn: Scenario, positions: np.ndarray, warm_starts: Sequence[Any] | None = None,
                   workers: int = 2, options: SolverOptions | None = None, chain_warm_starts: bool = True,
                   chunk_size: int = 6, should_stop: Any = None, pool: SolverPool | None = None,
                   stats: dict | None = None) -> list[SlotResult]:
    """Solve (P2.2n) for every slot: one position per slot (P, 2), or a path per slot (P, K, 2)
    (slot-integrated, see :func:`solve_slot`); the slots of (P2.2) decouple (Section III-A).

    Slots are cut into fixed contiguous chunks of ``chunk_size`` (independent of ``workers``, so the
    results do not depend on the worker count); inside a chunk each slot is warm-started from the
    previous slot's solution when ``chain_warm_starts`` and no explicit ``warm_starts[n]`` is given.
    Chunks run in ``workers`` processes (forkserver, else spawn): a new pool for this call, or
    ``pool`` (a :class:`SolverPool` kept across calls; its own worker count), the output keeps the
    slot order.  ``should_stop()`` (optional) is polled between chunks and every 0.5 s while
    workers run; when it returns true the workers are terminated and :class:`SolveCancelled` is
    raised, so the work of one call is bounded by its caller (a service deadline, a shutdown).
    ``stats`` (optional dict) receives the call's figures: wall time, whether a pool was started,
    slots solved / skipped, conic solves, polishes, SCA iterations, the workers' solve seconds and
    the pickled size of the jobs (what goes to the workers).
    """
    def check() -> None:
        if should_stop is not None and should_stop():
            raise SolveCancelled('solve cancelled')

    t_call = time.perf_counter()
    pos = np.asarray(positions, dtype=float)
    pos = pos.reshape(-1, 2) if pos.ndim <= 2 else pos.reshape(pos.shape[0], -1, 2)
    P = len(pos)
    opts = options or SolverOptions()
    warms = list(warm_starts) if warm_starts is not None else [None] * P
    if len(warms) != P:
        raise ValueError(f'warm_starts has {len(warms)} entries for {P} positions')
    chunk_size = max(1, int(chunk_size))
    jobs = [(scn, pos[i:i + chunk_size], warms[i:i + chunk_size], opts, chain_warm_starts)
            for i in range(0, P, chunk_size)]
    n_workers = pool.workers if pool is not None else int(workers)
    n_workers = max(1, min(n_workers, len(jobs)))
    started = False
    if n_workers == 1:
        chunks = []
        for j in jobs:
            check()
            chunks.append(_solve_chunk(j))
    else:
        own = pool is None
        holder = SolverPool(n_workers) if own else pool
        started = not holder.alive
        try:
            mpool = holder.get()
            if should_stop is None:
                chunks = mpool.map(_solve_chunk, jobs, chunksize=1)
            else:
                it = mpool.imap(_solve_chunk, jobs, chunksize=1)
                chunks = []
                while len(chunks) < len(jobs):
                    check()
                    try:
                        chunks.append(it.next(timeout=0.5))
                    except mp.TimeoutError:
                        continue
        except BaseException:
            holder.terminate()        # a cancelled or failed call leaves no worker running
            raise
        if own:
            holder.terminate()        # as the former ``with Pool(...)``: its exit terminates
    out = [r for c in chunks for r in c]
    if stats is not None:
        import pickle
        stats.update(wall_s=time.perf_counter() - t_call, pool_started=started, workers=n_workers,
                     slots=P, skipped=sum(r.skipped for r in out), converged=sum(r.converged for r in out),
                     sdp_solves=sum(r.sdp_solves for r in out), polish_steps=sum(r.polish_steps for r in out),
                     sca_iterations=sum(r.sca_iterations for r in out),
                     solve_s=sum(r.solve_time_s for r in out), sdp_s=sum(r.sdp_time_s for r in out),
                     job_bytes=len(pickle.dumps(jobs)) if n_workers > 1 else 0)
    return out


def _worker_init() -> None:
    # One BLAS thread per worker: the workers already use the cores.  numpy (and its OpenBLAS)
    # is loaded before this initializer runs, so the environment variables only reach libraries
    # loaded later; the loaded OpenBLAS is set directly, for the worker's whole life.
    for var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
        os.environ.setdefault(var, '1')
    blas_threads(1).__enter__()
