"""The beams in force slot by slot (isac_beamformer.beams_in_force, no ROS graph): the plan's slots
until a revision's first slot, a revision refused once its first slot is served, the newest of
several due revisions wins, an older one never replaces a newer one."""
from types import SimpleNamespace

from builtin_interfaces.msg import Time

from isac_beamformer.beams_in_force import PlannedBeams
from isac_common.simtime import stamp_ns


def _schedule(revision, first_slot, labels):
    return SimpleNamespace(revision=revision, first_slot=first_slot, slots=list(labels))


def _stamp(t_plan):
    ns = stamp_ns(t_plan)
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _serve(beams, slot):
    out, adopted = beams.slot(slot)
    beams.last_served = slot
    return out, adopted


def test_a_revision_is_in_force_from_its_first_slot_if_not_served():
    beams = PlannedBeams()
    assert 'no plan' in beams.take(_schedule(1, 2, ['r1'] * 8))       # a revision before any plan
    assert beams.take(_schedule(0, 0, [f'p{i}' for i in range(10)])) == ''
    assert _serve(beams, 0) == ('p0', None) and _serve(beams, 1) == ('p1', None)
    assert beams.take(_schedule(1, 3, [f'r1.{i}' for i in range(3, 10)])) == ''
    assert 'already served' in beams.take(_schedule(2, 1, ['late'] * 9))   # slot 1 was served
    assert _serve(beams, 2) == ('p2', None)                                # not yet in force
    out, adopted = _serve(beams, 3)
    assert out == 'r1.3' and adopted.revision == 1 and beams.revision == 1
    assert _serve(beams, 4) == ('r1.4', None)                              # adopted once


def test_the_newest_due_revision_wins_and_an_older_never_replaces_it():
    beams = PlannedBeams()
    beams.take(_schedule(0, 0, [f'p{i}' for i in range(10)]))
    beams.take(_schedule(2, 4, [f'r2.{i}' for i in range(4, 10)]))
    beams.take(_schedule(1, 3, [f'r1.{i}' for i in range(3, 10)]))
    assert _serve(beams, 3)[0] == 'r1.3'
    out, adopted = _serve(beams, 4)
    assert out == 'r2.4' and adopted.revision == 2
    beams.take(_schedule(1, 6, ['stale'] * 4))                          # older than the one in force
    assert _serve(beams, 6) == ('r2.6', None) and beams.revision == 2
    both = PlannedBeams()                       # two revisions due at once (slots 3 and 4 never entered)
    both.take(_schedule(0, 0, [f'p{i}' for i in range(10)]))
    both.take(_schedule(2, 4, [f'r2.{i}' for i in range(4, 10)]))
    both.take(_schedule(1, 3, [f'r1.{i}' for i in range(3, 10)]))
    out, adopted = both.slot(5)
    assert out == 'r2.5' and adopted.revision == 2 and both.pending == []
    beams.take(_schedule(0, 0, [f'q{i}' for i in range(10)]))            # a new plan starts over
    assert beams.revision == 0 and beams.last_served == -1 and beams.slot(6) == ('q6', None)


def test_due_names_a_slot_once_and_in_force_stamps_it():
    beams = PlannedBeams()
    assert beams.due(_stamp(0.0), 10.0) is None                          # no plan yet
    beams.take(_schedule(0, 0, [SimpleNamespace(header=SimpleNamespace(), label=i) for i in range(10)]))
    assert beams.due(_stamp(-0.5), 10.0) is None                         # before the plan's start
    assert beams.due(_stamp(2.5), 10.0) == 2                              # 10 s, 10 slots: slot 2
    beams.last_served = 2
    assert beams.due(_stamp(2.9), 10.0) is None and beams.due(_stamp(3.0), 10.0) == 3
    out, _ = beams.slot(3)
    stamp = _stamp(3.0)
    beams.in_force(out, 3, 10.0, stamp)
    assert (out.slot, out.revision, out.slot_start_s, out.slot_end_s) == (3, 0, 3.0, 4.0)
    assert out.header.stamp is stamp and out.header.frame_id == 'map'
