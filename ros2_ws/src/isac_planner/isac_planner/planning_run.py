"""One planning run of the planner node, without rclpy: Algorithm 1 for the scheme (or the plan read
back from the plan cache, isac_planner.plan_cache), its outcome, and which run is in progress
(:class:`RunSlot`).  The node runs it in a worker thread and publishes what it returns."""
from __future__ import annotations

import dataclasses
import pathlib
import threading
import time
import traceback
from typing import Any, Callable, Optional

from isac_common.scenario import Scenario
from isac_planner import plan_cache
from isac_planner.beamformer_calls import BeamformerUnavailable
from isac_planner.options import PlannerOptions
from isac_planner.results import failed_progress, final_progress


class RunSlot:
    """The planning run in progress (None: idle).  It ends when the run publishes its last status,
    not when its thread ends: a client that sees 'failed' or 'done' and asks again at once is not
    told 'already planning'.  Only the run itself clears it (:meth:`end`)."""

    def __init__(self) -> None:
        self.worker: Optional[threading.Thread] = None
        self._lock = threading.Lock()
        self.started = time.monotonic()   # of the run in progress (status elapsed_s)

    def start(self, target: Callable[[], None]) -> bool:
        """Start ``target`` in a new worker thread, unless a run is in progress (False)."""
        with self._lock:
            if self.worker is not None:
                return False
            self.worker = worker = threading.Thread(target=target, daemon=True)
        worker.start()
        return True

    def end(self) -> None:
        """The calling run no longer counts as planning (a no-op from another thread)."""
        with self._lock:
            if self.worker is threading.current_thread():
                self.worker = None


def plan_once(scenario: Scenario, scheme: str, options: PlannerOptions, beamform: Optional[Callable],
              on_progress: Callable[[Any], None], cache_dir: str, key: str, log: Any) -> tuple[Any, bool, str]:
    """(the plan or None, whether it came from the cache, '' or why the run produced no plan).
    With ``cache_dir`` and ``key``, an accepted plan of that key is read back instead of planned,
    and a new accepted plan is stored."""
    from isac_planner.planner import plan
    cached = plan_cache.load(pathlib.Path(cache_dir), key) if cache_dir and key else None
    try:
        if cached is not None:
            log.info(f'plan {scheme} read from the plan cache ({key[:12]} in {cache_dir})')
            return cached, True, ''
        res = plan(scenario, scheme, options, beamform=beamform, on_progress=on_progress)
        if cache_dir and key and plan_cache.store(pathlib.Path(cache_dir), key, res) is not None:
            log.info(f'plan {scheme} stored in the plan cache ({key[:12]})')
        return res, False, ''
    except BeamformerUnavailable as exc:
        return None, False, str(exc)
    except Exception as exc:  # report as a status, not a traceback on the console
        log.debug(traceback.format_exc())
        return None, False, f'{type(exc).__name__}: {exc}'


def execute(scenario: Scenario, scheme: str, options: PlannerOptions, beamform: Optional[Callable], out: Any,
            slot: RunSlot, publish_plan: Callable[[Any], None], cache_dir: str, key: str, log: Any
            ) -> tuple[Any, bool]:
    """One planning run from start to its last status (``out``: isac_planner.planner_outputs; the
    run leaves ``slot`` before its last status goes out).  Returns (the plan or None, whether it was
    published and accepted): a plan failing its acceptance test is published for inspection and for
    ``isac mission --fly-infeasible``, never called done."""
    t0 = slot.started = time.monotonic()

    def end(progress: Any) -> None:
        slot.end()
        out.progress(progress)

    res, cached, error = plan_once(scenario, scheme, options, beamform, out.progress, cache_dir, key, log)
    if not error and res.status == 4:
        error = res.message
    if error:
        log.error(f'planning failed: {error}')
        end(failed_progress(scheme, error, time.monotonic() - t0))
        return res, False
    publish_plan(res)
    if not res.success:
        log.error(f'plan {scheme} fails its acceptance test: {res.message}')
        end(final_progress(res, scheme, time.monotonic() - t0))
        return res, False
    done = final_progress(res, scheme, time.monotonic() - t0)
    if cached:
        done = dataclasses.replace(done, message=done.message + f' (from the plan cache, key {key[:12]})')
    end(done)
    log.info(f'plan {scheme} published: R_ave {res.avg_rate:.4f} bits/s/Hz after {res.nit} outer iterations in '
             f'{time.monotonic() - t0:.1f} s (status {res.status}: {res.message})')
    return res, True
