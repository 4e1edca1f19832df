"""Which plan revision is in force (docs/ARCHITECTURE.md, "Revision contract"), without rclpy: the
one rule the plant (its tracker's reference, uav_dynamics_sim.plan_adoption.Adoptions) and the
beamformer (the planned beams, isac_beamformer.beams_in_force.PlannedBeams) both apply.

Revision 0 (the initial plan, slots 0 .. P-1 of (39)) is in force from tau_0.  A revision r > 0
carries the slots f .. P-1 (``first_slot`` f) and comes into force at the boundary tau_f = f T_s,
only if it arrived before the flight entered tau_f (no jump into a running slot); of several due
at one boundary the newest wins (the others are dropped, uncounted), and a revision not newer than
the one in force never comes into force (refused: an older plan never comes back).

Boundaries are indexed b (tau_b = b T_s); a consumer asks :meth:`RevisionsInForce.due` with
``at`` (the boundary it stands on, or None between two) and ``entered`` (the first boundary not yet
entered; at a boundary that is ``at`` itself, which may still be switched at), e.g. from plan time
by :func:`boundary_position`.
"""
from __future__ import annotations

import math
from typing import Generic, Optional, Protocol, TypeVar

__all__ = ['Revision', 'RevisionsInForce', 'boundary_position']


class Revision(Protocol):
    """What the rule reads of a revision: its number r and its first slot f (a ReadyRevision of the
    plant, a BeamformingSchedule message of the beamformer)."""

    revision: int
    first_slot: int


R = TypeVar('R', bound=Revision)


def boundary_position(t_rel: float, slot_dur: float) -> tuple[Optional[int], int]:
    """(index b of the boundary tau_b the flight stands on at plan time ``t_rel`` or None, the first
    boundary not yet entered): at a boundary that is b itself (it may still be switched at), between
    boundaries the next one.  A boundary is stood on within 1e-9 slots."""
    rel = t_rel / slot_dur
    b = int(round(rel))
    if abs(rel - b) < 1e-9:
        return b, b
    return None, int(math.floor(rel)) + 1


class RevisionsInForce(Generic[R]):
    """The revision in force (``revision``), the revisions waiting for their boundary (``pending``)
    and the count of those refused (``refused``).

    ``catch_up`` is the one difference between the two consumers, on purpose: they see the flight
    at different grains.  The plant (False) asks at the start of every control period, so it stands
    on every boundary: a revision comes into force exactly at its own tau_f, and one whose tau_f was
    passed (e.g. a boundary between two control periods) is refused.  The beamformer (True) asks once
    per slot it serves, in order, at the slot's first odometry sample (``at`` = ``entered`` = that
    slot), and refuses a revision for a served slot when it arrives (:meth:`offer` with ``entered``):
    a pending revision whose first slot was skipped (no sample in it) comes into force at the next
    slot served, as its beams cover that slot too."""

    def __init__(self, catch_up: bool) -> None:
        self.catch_up = bool(catch_up)
        self.revision = 0              # the revision in force (0: the initial plan)
        self.pending: list[R] = []     # arrived, waiting for their boundary
        self.refused = 0               # refused so far (late or not newer than the one in force)

    def reset(self) -> None:
        """A new initial plan: revision 0 in force, nothing pending (the count of refusals kept)."""
        self.revision, self.pending = 0, []

    def offer(self, item: R, entered: Optional[int] = None) -> bool:
        """Hold an arrived revision for its boundary; with ``entered`` (the first boundary not yet
        entered when it arrives) one whose boundary was entered already is refused and counted
        (False).  Without it (a consumer that does not know the flight's time when a revision
        arrives) the check is :meth:`due`'s."""
        if entered is not None and int(item.first_slot) < entered:
            self.refused += 1
            return False
        self.pending.append(item)
        return True

    def due(self, at: Optional[int], entered: int) -> tuple[Optional[R], list[R]]:
        """(the revision that comes into force now or None, the revisions refused now, counted):
        standing on boundary ``at`` (None: between boundaries, nothing comes into force), the newest
        pending revision newer than the one in force whose first slot is ``at`` (``catch_up``: at or
        before ``at``); refused, those not newer than the one in force and those whose boundary is
        before ``entered``; the others stay pending.  The one returned is in force once the consumer
        calls :meth:`adopt` (after switching to it)."""
        now, refused, later = [], [], []
        for item in self.pending:
            f = int(item.first_slot)
            if int(item.revision) <= self.revision:
                refused.append(item)
            elif at is not None and (f <= at if self.catch_up else f == at):
                now.append(item)
            elif f < entered:
                refused.append(item)
            else:
                later.append(item)
        self.pending = later
        self.refused += len(refused)
        return (max(now, key=lambda it: int(it.revision)) if now else None), refused

    def adopt(self, item: R) -> None:
        """``item`` (returned by :meth:`due`, or forced in) is the revision in force from now."""
        self.revision = int(item.revision)
