"""The plant's plan intake without rclpy: the initial plan's waypoints and profile paired by stamp
(:class:`PlanIntake`), and plan revisions (receding-horizon replanning, ``revision`` > 0 on the
plan topics): pairing a revision's waypoints and profile by stamp, and the adoption bookkeeping at
the slot boundaries (docs/ARCHITECTURE.md, "Receding-horizon replanning").

A revision covers slots first_slot .. P-1.  It is adopted -- the tracker's reference (and
feed-forward) switched -- exactly at the boundary tau_first, and only if the flight has not yet
entered that boundary: a revision that arrives later is refused and counted (no jumps into a
running slot; the rule, shared with the beamformer: isac_common.revisions).  The record
(revision in force, (revision, plan time) of every adoption, refusals) is what FlightStatus carries.
"""
from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Optional

from isac_common.plan import plan_from_messages
from isac_common.revisions import RevisionsInForce, boundary_position

from .conversions import profile_matches, revision_reference, splice_reference
from .reference import Reference

__all__ = ['PlanIntake', 'RevisionIntake', 'ReadyRevision', 'boundary_position', 'Adoptions']


class PlanIntake:
    """The initial plan (one a plant run).  Its waypoints and control profile are latched, so they
    arrive in either order; they are one plan when their stamps agree (:func:`profile_matches`).
    Once the waypoints are in (``state`` 'starting'), the profile is waited for ``wait_s`` wall
    seconds, then the waypoints fly alone.  ``state``: 'waiting' -> 'starting' -> 'flying' (the
    node sets it, and 'complete' / 'aborted', or 'waiting' again for a plan it could not fly)."""

    def __init__(self, wait_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        self.wait_s, self._clock = float(wait_s), clock
        self.state = 'waiting'
        self.waypoints: Optional[Any] = None
        self.profile: Optional[Any] = None
        self.deadline = math.inf

    def take_profile(self, msg: Any) -> Optional[bool]:
        """Hold an initial plan's (valid) profile: None if it is ignored (a plan flies or has flown),
        else whether it completes the waypoints that wait for it."""
        if self.state not in ('waiting', 'starting'):
            return None
        self.profile = msg
        return self.state == 'starting' and profile_matches(msg, self.waypoints)

    def take_waypoints(self, msg: Any) -> None:
        """Hold the initial plan's (valid) waypoints; the profile is waited for from now."""
        self.waypoints, self.state = msg, 'starting'
        self.deadline = self._clock() + self.wait_s

    @property
    def matched(self) -> bool:
        return profile_matches(self.profile, self.waypoints)

    def due(self) -> Optional[tuple[Any, Optional[Any]]]:
        """(waypoints, their profile or None) once the plan may fly -- its profile is in, or the wait
        is over --, else None."""
        if self.state != 'starting':
            return None
        matched = self.matched
        if not matched and self._clock() < self.deadline:
            return None
        return self.waypoints, (self.profile if matched else None)


class RevisionIntake:
    """A revision's waypoints and profile arrive in either order on two latched topics; they are
    one revision when their header stamps agree (as for the initial plan, :func:`profile_matches`)."""

    def __init__(self, max_unpaired: int = 8) -> None:
        self.max_unpaired = max_unpaired
        self._by_stamp: dict = {}

    def add(self, kind: str, msg: Any) -> Optional[tuple[Any, Any]]:
        """Take one message (``kind`` 'waypoints' or 'profile'); the (waypoints, profile) pair once
        both of its stamp are in, else None.  Raises ValueError for a pair whose (revision,
        first_slot) disagree.  Beyond ``max_unpaired`` stamps the oldest unpaired one is dropped."""
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        entry = self._by_stamp.setdefault(key, {})
        entry[kind] = msg
        if len(self._by_stamp) > self.max_unpaired:
            self._by_stamp.pop(next(iter(self._by_stamp)))
        if 'profile' not in entry or 'waypoints' not in entry:
            return None
        del self._by_stamp[key]
        wp, prof = entry['waypoints'], entry['profile']
        if (wp.revision, wp.first_slot) != (prof.revision, prof.first_slot):
            raise ValueError(f'waypoints ({wp.revision}, slot {wp.first_slot}) and '
                             f'profile ({prof.revision}, slot {prof.first_slot}) disagree')
        return wp, prof

    def ready(self, kind: str, msg: Any, params: Any, use_feedforward: bool) -> Optional['ReadyRevision']:
        """:meth:`add`, and for a complete pair the tracker's reference and feed-forward
        (:func:`revision_reference`); ValueError with the log line of a refused revision."""
        try:
            pair = self.add(kind, msg)
        except ValueError as exc:
            raise ValueError(f'plan revision refused: {exc}') from None
        if pair is None:
            return None
        wp, prof = pair
        try:
            ref, ff = revision_reference(plan_from_messages(wp, prof), params, use_feedforward)
        except ValueError as exc:
            raise ValueError(f'plan revision {wp.revision} refused: {exc}') from None
        return ReadyRevision(int(wp.revision), int(wp.first_slot), ref, ff)

    def __len__(self) -> int:
        return len(self._by_stamp)


@dataclass
class ReadyRevision:
    """A complete revision waiting for its boundary: the tracker's new reference and feed-forward."""

    revision: int
    first_slot: int
    reference: Reference
    feedforward: Optional[Any]


class Adoptions:
    """Revisions ready for their boundary, and the record of what became of them: the rule is
    :class:`isac_common.revisions.RevisionsInForce` (``catch_up`` False: asked at every control
    period, a revision is adopted exactly at its own boundary).  ``add`` runs in the executor's
    thread, ``due`` / ``adopt`` in the flight's: the book is locked."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.book: RevisionsInForce[ReadyRevision] = RevisionsInForce(catch_up=False)
        self.adopted: list[tuple[int, float]] = [(0, 0.0)]   # (revision, plan time of its switch)

    @property
    def revision(self) -> int:
        """The revision in force."""
        return self.book.revision

    @property
    def refused(self) -> int:
        return self.book.refused

    @property
    def pending(self) -> bool:
        return bool(self.book.pending)

    def add(self, item: ReadyRevision) -> None:
        with self._lock:
            self.book.offer(item)

    def due(self, t_rel: float, slot_dur: float) -> tuple[Optional[ReadyRevision], list[ReadyRevision]]:
        """At the start of a control period (flight time ``t_rel``): (the newest ready revision whose
        first slot starts now, or None; the revisions refused now, counted: their boundary has been
        entered already, or the one in force is as new or newer).  The others stay ready."""
        with self._lock:
            return self.book.due(*boundary_position(t_rel, slot_dur))

    def adopt(self, tracker: Any, item: ReadyRevision, slot_dur: float, bumpless: bool = True) -> float:
        """Switch ``tracker`` to ``item`` at its boundary and record it; returns the switch time.
        A waypoint reference without attitude replacing one without attitude is spliced onto the
        old one (continuous attitude trim, :func:`splice_reference`); the integrators are kept and,
        ``bumpless``, the position integrator takes up the jump of the outer loop's command
        (:meth:`uav_dynamics_sim.controller.CascadedPidTracker.switch_reference`)."""
        t_switch = item.first_slot * slot_dur
        ref, ff = item.reference, item.feedforward
        if (ff is None and not ref.has_attitude and tracker.reference is not None
                and not tracker.reference.has_attitude):
            ref = splice_reference(tracker.reference, ref, t_switch)
        tracker.switch_reference(ref, ff, bumpless)
        self.book.adopt(item)
        self.adopted.append((item.revision, t_switch))
        return t_switch
