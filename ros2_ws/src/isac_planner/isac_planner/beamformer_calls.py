"""The planner's calls of the beamformer service (``isac_beamformer/solve``) during planning, from
its worker thread: the request of one beamforming step (the scenario's moving users per slot), a
"busy" answer (the service's queue is full, or the request waited over its max_queue_wait_s)
retried after 1 s, doubling to 8 s (isac_beamformer.request_queue.backoff_delays), each retry
reported, until ``call_timeout_s`` from the first call; the answer validated before the planner
computes with it.  Before the first request a probe proves the reply path (:meth:`check_reply_path`).

No rclpy import: the client comes from the node's ``make_client()``; a call is ``call_async`` with
the worker waiting on the future, so the node's executor keeps spinning (no deadlock)."""
from __future__ import annotations

import threading
import time
from typing import Any, Callable

import numpy as np

from isac_beamformer.request_queue import backoff_delays, is_busy
from isac_common.errors import InputError
from isac_common.limits import Limits
from isac_common.scenario import Scenario
from isac_planner.conversions import slots_from_response, solve_request
from isac_planner.moving_users import planning_users

# patience of one reply-path probe [s]: the server refuses an empty request at once, so only a
# lost reply waits this long
REPLY_PROBE_PATIENCE_S = 10.0


class BeamformerUnavailable(RuntimeError):
    pass


class BeamformerCalls:
    """``beamform(positions, warm_starts)`` for Algorithm 1 through the service.  ``pv`` reads the
    node's parameters (service_timeout_s, call_timeout_s), ``gain_margin()`` the planned margin,
    ``on_retry(text)`` reports a busy retry, ``stop`` ends every wait (shutdown), ``log`` is the
    node's logger."""

    def __init__(self, make_client: Callable[[], Any], destroy_client: Callable[[Any], Any], scenario: Scenario,
                 limits: Limits, pv: Callable[[str], Any], gain_margin: Callable[[], float],
                 on_retry: Callable[[str], None], stop: threading.Event, log: Any) -> None:
        self.make_client, self.destroy_client = make_client, destroy_client
        self.scenario, self.limits, self.pv, self.gain_margin = scenario, limits, pv, gain_margin
        self.on_retry, self.stop, self.log = on_retry, stop, log
        self.client = make_client()
        self.reply_path_checked = False      # check_reply_path: the first reply reached us

    def beamform(self, positions: np.ndarray, warm_starts: Any = None) -> list:
        if not self.client.service_is_ready():
            timeout = float(self.pv('service_timeout_s'))
            self.log.info(f'waiting up to {timeout:.0f} s for /isac_beamformer/solve')
            if not self.client.wait_for_service(timeout_sec=timeout):
                raise BeamformerUnavailable(
                    f'beamformer service /isac_beamformer/solve not available within {timeout:.0f} s')
        if not self.reply_path_checked:
            self.check_reply_path()
        users = planning_users(self.scenario)    # users that move (the scenario's tracks), else None
        if users is not None and len(users) != len(positions):
            users = None
        request = solve_request(positions, warm_starts, self.scenario, self.gain_margin(), slot_users=users)
        timeout = float(self.pv('call_timeout_s'))
        first = time.monotonic()
        deadline = first + timeout
        delays = backoff_delays()
        retries, busy = 0, ''
        while True:
            try:
                resp = self.call_once(request, deadline)
            except BeamformerUnavailable as exc:   # the deadline passed during a retry: say why it was one
                raise BeamformerUnavailable(f'{exc} after {retries} busy retries (last: {busy})' if busy
                                            else str(exc)) from None
            if not is_busy(resp.message):
                break
            busy = resp.message
            delay = next(delays)
            waited = time.monotonic() - first
            if time.monotonic() + delay > deadline:
                raise BeamformerUnavailable(
                    f'beamformer busy: gave up after {retries} retries in {waited:.0f} s (call_timeout_s = '
                    f'{timeout:g}): {resp.message}')
            retries += 1
            self.on_retry(f'beamformer busy: retry {retries} in {delay:g} s ({waited:.0f} s of call_timeout_s = '
                          f'{timeout:g}): {resp.message}')
            if self.stop.wait(delay):
                raise BeamformerUnavailable('shutting down')
        try:   # the answer comes from the graph: validated before the planner computes with it
            return slots_from_response(resp, len(positions), self.scenario, self.limits)
        except InputError as exc:
            raise BeamformerUnavailable(f'beamformer answer refused: {exc}') from None

    def check_reply_path(self) -> None:
        """Before the first real request: an empty probe request, re-sent until its answer arrives.

        A client sees the service "ready" once its own readers and writers matched the server's; the
        server's reply writer can match the client's reply reader later (discovery is not
        symmetric), and a reply sent before then is lost: measured in a loaded hostile-message
        mission, the planner's first request (sent the instant the service became ready) was solved
        and answered, and the planner waited for its 900 s call timeout.  The probe has no positions:
        the server refuses it at once, before its queue (no solve, no queue place), and that answer
        proves the reply path matched both ways."""
        from isac_msgs.srv import SolveBeamforming as Srv
        probe = Srv.Request()
        deadline = time.monotonic() + float(self.pv('call_timeout_s'))
        for attempt in range(1, 1000):
            try:
                self.call_once(probe, min(deadline, time.monotonic() + REPLY_PROBE_PATIENCE_S))
                break
            except BeamformerUnavailable:
                if self.stop.is_set() or time.monotonic() > deadline:
                    raise
                # a reply path that stays dead (seen after killed processes left shared-memory
                # transport segments behind: every reply of the server lost, for minutes) heals
                # with new endpoints: the client is made again before the next probe
                self.log.warning(f'beamformer probe {attempt} unanswered within {REPLY_PROBE_PATIENCE_S:g} s: '
                                 'client re-created, probe re-sent')
                self.destroy_client(self.client)
                self.client = self.make_client()
                self.client.wait_for_service(timeout_sec=float(self.pv('service_timeout_s')))
        self.reply_path_checked = True

    def call_once(self, request: Any, deadline: float) -> Any:
        """One call of the service, waited for until ``deadline`` (monotonic) or shutdown."""
        done = threading.Event()
        future = self.client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        while not done.wait(0.5):
            if self.stop.is_set() or time.monotonic() > deadline:
                self.client.remove_pending_request(future)
                raise BeamformerUnavailable('shutting down' if self.stop.is_set() else
                                            'beamformer call timed out (call_timeout_s)')
        resp = future.result()
        if resp is None:
            raise BeamformerUnavailable('beamformer call failed (no response)')
        return resp
