"""Which planned beams are in force at a slot: the latched plan (``isac/plan/beamforming``, revision 0)
and its replans (revision > 0), each in force from its first slot if that slot was not served yet
(the rule, shared with the plant: :class:`isac_common.revisions.RevisionsInForce`, ``catch_up``).
No rclpy: the beamformer node hands in the schedule messages and asks for a slot's beams."""
from __future__ import annotations

from typing import Any, Optional

from isac_common.revisions import RevisionsInForce
from isac_common.simtime import plan_time, slot_of


class PlannedBeams:
    """The plan's beams and the revision in force, slot by slot (slots are served in order)."""

    def __init__(self) -> None:
        self.plan: Optional[Any] = None    # the BeamformingSchedule of revision 0
        # asked once per served slot: a revision whose first slot got no sample comes into force at
        # the next slot served (RevisionsInForce's catch_up); one for a served slot is refused
        self.book: RevisionsInForce[Any] = RevisionsInForce(catch_up=True)
        self.slots: dict = {}              # slot -> SlotBeamforming of the revision in force
        self.last_served = -1              # the newest slot whose beams were published

    @property
    def revision(self) -> int:
        """The revision of the slots in force (0 = the initial plan)."""
        return self.book.revision

    @property
    def pending(self) -> list:
        """Replans (revision > 0) waiting for their first slot."""
        return self.book.pending

    def take(self, msg: Any) -> str:
        """Take a schedule message; '' if taken, else why it is ignored (a revision for a slot
        already served, or before any plan)."""
        if msg.revision > 0:            # a replan: in force from its first slot, if not entered yet
            if self.plan is None or not self.book.offer(msg, entered=self.last_served + 1):
                return (f'beam schedule revision {msg.revision} ignored: slot {msg.first_slot} '
                        'already served (or no plan)')
            return ''
        self.plan = msg
        self.book.reset()
        self.slots = {}
        self.last_served = -1
        return ''

    def due(self, stamp: Any, horizon_s: float) -> Optional[int]:
        """The slot an odometry sample stamped ``stamp`` (sim time) is in, if its beams are not
        published yet; None without a plan, before the plan's start or for a served slot."""
        t = plan_time(stamp)
        if self.plan is None or t < -1e-9:
            return None
        slot = slot_of(t, horizon_s / len(self.plan.slots), len(self.plan.slots))
        return None if slot <= self.last_served else slot

    def in_force(self, out: Any, slot: int, horizon_s: float, stamp: Any) -> Any:
        """``out`` (a SlotBeamforming) as the beams in force of ``slot`` from the sample ``stamp``."""
        dur = horizon_s / len(self.plan.slots)
        out.slot, out.revision, out.slot_start_s, out.slot_end_s = slot, self.revision, slot * dur, (slot + 1) * dur
        out.header.stamp, out.header.frame_id = stamp, 'map'
        return out

    def slot(self, slot: int) -> tuple[Any, Optional[Any]]:
        """(the planned beams of ``slot`` in the revision in force, the revision message that came
        into force with it or None): the newest received revision, newer than the one in force,
        whose first slot is at or before ``slot`` (a late one was refused in :meth:`take`)."""
        adopted, _ = self.book.due(slot, slot)
        if adopted is not None:
            self.book.adopt(adopted)
            for i, s in enumerate(adopted.slots):
                self.slots[int(adopted.first_slot) + i] = s
        if slot in self.slots:
            return self.slots[slot], adopted
        return self.plan.slots[slot], adopted
