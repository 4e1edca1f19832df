"""The ``isac_beamformer/solve`` service's work, without rclpy: a request checked and turned into a
job (:func:`prepare`: sizes first, nothing is built from a request over the limits), and a job solved
into its response (:func:`solve_job`: per-slot SCA + SDR beams in each slot's world, stopped between
slot chunks at the request's deadline or at shutdown).  The node queues jobs
(isac_beamformer.request_queue) and answers with the response."""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

import numpy as np

from isac_beamformer import slot_solver, world_solve
from isac_beamformer.conversions import beams_from_msg, scenario_from_msg, slot_to_msg, slot_worlds_from_request
from isac_common import validation
from isac_common.errors import InputError
from isac_common.limits import Limits
from isac_common.scenario import Scenario


def solver_options(pv: Callable[[str], Any], gain_margin: float = -1.0) -> slot_solver.SolverOptions:
    """The node's solver options (parameter getter ``pv``); ``gain_margin`` >= 0 (a request's)
    replaces the default design margin of the slot paths' gains."""
    kw = dict(path_gain_margin=float(gain_margin)) if gain_margin >= 0 else {}
    return slot_solver.SolverOptions(rel_tol=float(pv('sca_tolerance')),
                                     max_iterations=int(pv('max_sca_iterations')),
                                     max_slot_iterations=int(pv('max_slot_sca_iterations')),
                                     **kw)


def prepare(req: Any, scenario: Scenario, limits: Limits, allow_override: bool) -> dict:
    """The scenario, positions, warm starts and slot worlds of a request, or InputError (sizes first:
    nothing is built from a request over the limits)."""
    scn = scenario
    limits.check('max_positions_per_request', 'positions', len(req.positions))
    if req.scenario.num_antennas > 0:
        if not allow_override:
            raise InputError('scenario overrides are refused (parameter allow_scenario_override)')
        validation.scenario_sizes(req.scenario, limits)
        try:
            scn = scenario_from_msg(req.scenario, scenario, limits=limits)
        except InputError as exc:
            raise InputError(f'invalid scenario override: {exc}') from None
    validation.solve_request(req, scn.num_antennas, scn.num_users, limits)
    positions = np.array([[p.x, p.y] for p in req.positions])
    pps = max(1, int(req.positions_per_slot))
    if pps > 1:   # slot paths (P, K, 2): slot-integrated beams
        positions = positions.reshape(-1, pps, 2)
    warm = [beams_from_msg(ws) if ws.w_real else None for ws in req.warm_start] if req.warm_start else None
    worlds = slot_worlds_from_request(req, scn)   # None: the scenario's users and targets everywhere
    return dict(scn=scn, positions=positions, warm=warm, worlds=worlds)


def solve_job(job: dict, workers: int, options: slot_solver.SolverOptions, max_request_s: float,
              stopping: threading.Event, stamp: Callable[[], Any]) -> tuple[Any, bool]:
    """Solve a prepared job (:func:`prepare` plus its ``req`` and ``resp``) into its response:
    one SlotBeamforming per slot (header stamp ``stamp()``), success iff every slot is optimal.
    Returns (response, solved): not solved is a request stopped over ``max_request_s`` or by
    ``stopping`` (answered unsuccessful, no slots)."""
    scn, positions, req, resp = job['scn'], job['positions'], job['req'], job['resp']
    t0 = time.monotonic()
    deadline = t0 + max_request_s
    try:
        results = world_solve.solve_world_schedule(
            scn, positions, job['worlds'], warm_starts=job['warm'], workers=workers, options=options,
            should_stop=lambda: stopping.is_set() or time.monotonic() > deadline)
    except slot_solver.SolveCancelled:
        resp.success = False
        resp.message = ('shutting down' if stopping.is_set() else
                        f'request stopped after {time.monotonic() - t0:.1f} s: over the limit '
                        f'max_request_s = {max_request_s:g} ({len(positions)} positions)')
        return resp, False
    starts = list(req.slot_start_s) or [0.0] * len(results)
    ends = list(req.slot_end_s) or [0.0] * len(results)
    for i, (res, pos) in enumerate(zip(results, positions)):
        m = slot_to_msg(res, i, pos.reshape(-1, 2)[0], scn, starts[i], ends[i])
        m.header.stamp = stamp()
        resp.slots.append(m)
    bad = [i for i, r in enumerate(results) if r.status != 'optimal']
    resp.success = not bad
    resp.message = (f'{len(results)} slots in {time.monotonic() - t0:.2f} s' if not bad else
                    f'{len(bad)} of {len(results)} slots not optimal: ' +
                    '; '.join(f'slot {i}: {results[i].status} {results[i].message}' for i in bad[:5]))
    return resp, True


class SolveWork:
    """The service's admission and work: :meth:`admit` checks a request at once (a bad one is not
    queued) and queues it (isac_beamformer.request_queue, ``queue`` set by the node); the queue's
    two hands: :meth:`run` solves a ticket's job in a solver thread, :meth:`reply` answers one
    unsolved; each completes the job's future (``job['done']``) with its response, whatever the
    solver did.  ``pv`` reads the node's parameters at each request, ``stamp()`` is the node's
    clock, ``log`` its logger, ``drops`` its isac_common.validation.DropLog."""

    def __init__(self, scenario: Scenario, limits: Limits, pv: Callable[[str], Any], max_request_s: float,
                 stopping: threading.Event, stamp: Callable[[], Any], log: Any, drops: Any) -> None:
        self.scenario, self.limits, self.pv, self.max_request_s = scenario, limits, pv, max_request_s
        self.stopping, self.stamp, self.log, self.drops = stopping, stamp, log, drops
        self.queue: Any = None

    def admit(self, req: Any, resp: Any, make_done: Callable[[], Any]) -> Any:
        """The future a queued request's response completes, or None: ``resp`` is answered now (a
        request refused by its check, or "busy")."""
        from isac_common.topics import SOLVE_BEAMFORMING
        t0 = time.monotonic()
        try:
            job = prepare(req, self.scenario, self.limits, bool(self.pv('allow_scenario_override')))
        except InputError as exc:
            resp.success, resp.message = False, str(exc)
            self.log.warning(f'solve request rejected: {resp.message}')
            return None
        done = make_done()
        done.add_done_callback(lambda _f: None)   # a done callback wakes the node's executor: its task resumes
        job.update(req=req, resp=resp, done=done)
        ticket = self.queue.submit(job)
        if isinstance(ticket, str):
            resp.success, resp.message = False, ticket
            self.drops.drop(SOLVE_BEAMFORMING + ' (busy)', resp.message)
            return None
        running, waiting = self.queue.state()
        self.log.info(f'solve request #{ticket.number} admitted ({len(req.positions)} positions, '
                      f'{time.monotonic() - t0:.3f} s to check): {running} solving, {waiting} waiting')
        return done

    def reply(self, ticket: Any, message: str) -> None:
        """Answer a queued request without solving it (its wait ran out, or shutdown)."""
        resp = ticket.job['resp']
        resp.success, resp.message = False, message
        self.log.warning(f'solve request #{ticket.number}: {message}')
        ticket.job['done'].set_result(resp)

    def run(self, ticket: Any) -> None:
        """A solver thread: solve a request and complete its future (whatever the solver did)."""
        job = ticket.job
        try:
            self.log.info(f'solve request #{ticket.number}: solving {len(job["req"].positions)} positions '
                          f'({len(job["positions"])} slots) after {ticket.waited_s:.1f} s in the queue')
            resp, solved = solve_job(job, int(self.pv('workers')), solver_options(self.pv, job['req'].gain_margin),
                                     self.max_request_s, self.stopping, self.stamp)
            # two call sites: rclpy fixes a call site's severity on its first call
            if solved:
                self.log.info(f'solve request #{ticket.number}: {resp.message}')
            else:
                self.log.warning(f'solve request #{ticket.number}: {resp.message}')
        except Exception as exc:  # the service must answer, whatever the solver did
            resp = job['resp']
            resp.success, resp.message = False, f'solver error: {type(exc).__name__}: {exc}'
            self.log.error(resp.message)
        job['done'].set_result(resp)
