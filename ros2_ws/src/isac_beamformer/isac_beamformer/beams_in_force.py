"""Which planned beams are in force at a slot: the latched plan (``isac/plan/beamforming``, revision 0)
and its replans (revision > 0), each in force from its first slot if that slot was not served yet.
No rclpy: the beamformer node hands in the schedule messages and asks for a slot's beams."""
from __future__ import annotations

from typing import Any, Optional

from isac_common.simtime import plan_time, slot_of


class PlannedBeams:
    """The plan's beams and the revision in force, slot by slot (slots are served in order)."""

    def __init__(self) -> None:
        self.plan: Optional[Any] = None    # the BeamformingSchedule of revision 0
        self.revision = 0                  # revision of the slots in force (0 = the initial plan)
        self.pending: list = []            # replans (revision > 0) waiting for their first slot
        self.slots: dict = {}              # slot -> SlotBeamforming of the revision in force
        self.last_served = -1              # the newest slot whose beams were published

    def take(self, msg: Any) -> str:
        """Take a schedule message; '' if taken, else why it is ignored (a revision for a slot
        already served, or before any plan)."""
        if msg.revision > 0:            # a replan: in force from its first slot, if not entered yet
            if self.plan is None or msg.first_slot <= self.last_served:
                return (f'beam schedule revision {msg.revision} ignored: slot {msg.first_slot} '
                        'already served (or no plan)')
            self.pending.append(msg)
            return ''
        self.plan = msg
        self.revision, self.pending, self.slots = 0, [], {}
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
        into force with it or None): the newest received revision whose first slot is at or
        before ``slot`` (a late one was refused in :meth:`take`)."""
        due = [m for m in self.pending if m.first_slot <= slot]
        adopted = None
        if due:
            rev = max(due, key=lambda m: m.revision)
            self.pending = [m for m in self.pending if m.first_slot > slot]
            if rev.revision > self.revision:
                self.revision = int(rev.revision)
                for i, s in enumerate(rev.slots):
                    self.slots[int(rev.first_slot) + i] = s
                adopted = rev
        if slot in self.slots:
            return self.slots[slot], adopted
        return self.plan.slots[slot], adopted
