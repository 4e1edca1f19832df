"""The one revision-in-force rule (isac_common.revisions.RevisionsInForce), at the plant's grain (asked
every control period) and the beamformer's (asked once per served slot), against tables written by
hand: which revision is in force at which plan time / slot, which are refused and counted."""
from types import SimpleNamespace

from isac_common.revisions import RevisionsInForce, boundary_position


def _rev(r, f):
    return SimpleNamespace(revision=r, first_slot=f)


def _fly(book, period, slot_dur, t_end, arrivals):
    """Ask ``book`` at every control period start t = k * period (the plant's loop); ``arrivals``
    {t: [revisions]} are offered just before the period at t.  Returns {t: revision in force after
    the period's question} and the refused (revision, t) pairs."""
    in_force, refused = {}, []
    k = 0
    while k * period <= t_end + 1e-12:
        t = k * period
        for item in arrivals.get(t, []):
            book.offer(item)
        item, gone = book.due(*boundary_position(t, slot_dur))
        refused += [(g.revision, t) for g in gone]
        if item is not None:
            book.adopt(item)
        in_force[t] = book.revision
        k += 1
    return in_force, refused


def test_plant_grain_adopts_exactly_at_the_first_boundary_and_refuses_a_passed_one():
    # T_s = 2 s, 0.5 s periods: r1 (slot 2, tau = 4 s) and r2 (slot 3, tau = 6 s) known at t = 0;
    # r3 for slot 1 arrives at t = 3 s (tau_1 = 2 s passed): refused at once
    book = RevisionsInForce(catch_up=False)
    got, refused = _fly(book, 0.5, 2.0, 8.0, {0.0: [_rev(1, 2), _rev(2, 3)], 3.0: [_rev(3, 1)]})
    expected = {0.0: 0, 0.5: 0, 1.0: 0, 1.5: 0, 2.0: 0, 2.5: 0, 3.0: 0, 3.5: 0,
                4.0: 1, 4.5: 1, 5.0: 1, 5.5: 1, 6.0: 2, 6.5: 2, 7.0: 2, 7.5: 2, 8.0: 2}
    assert got == expected
    assert refused == [(3, 3.0)] and book.refused == 1 and book.pending == []


def test_plant_grain_refuses_a_boundary_it_never_stands_on():
    # 0.75 s periods and T_s = 2 s: t = 0, 0.75, 1.5, 2.25 -- tau_1 = 2 s falls between two periods
    book = RevisionsInForce(catch_up=False)
    got, refused = _fly(book, 0.75, 2.0, 3.0, {0.0: [_rev(1, 1)]})
    assert set(got.values()) == {0} and refused == [(1, 2.25)]


def test_newest_due_wins_older_dropped_uncounted_and_an_older_never_comes_back():
    book = RevisionsInForce(catch_up=False)
    for item in (_rev(1, 2), _rev(3, 2), _rev(2, 2)):
        book.offer(item)
    assert book.due(None, 2) == (None, [])                # between boundaries: nothing in force
    item, refused = book.due(2, 2)
    assert item.revision == 3 and refused == [] and book.pending == [] and book.refused == 0
    book.adopt(item)
    book.offer(_rev(2, 4))                                # older than the one in force, at its own boundary
    item, refused = book.due(4, 4)
    assert item is None and [r.revision for r in refused] == [2] and book.revision == 3 and book.refused == 1


def test_beamformer_grain_refuses_a_served_slot_on_arrival_and_catches_up_a_skipped_one():
    book = RevisionsInForce(catch_up=True)
    in_force = {}
    for slot in (0, 1):                                   # slots served in order
        item, _ = book.due(slot, slot)
        in_force[slot] = book.revision
    assert book.offer(_rev(1, 1), entered=2) is False and book.refused == 1   # slot 1 served
    assert book.offer(_rev(2, 2), entered=2) is True
    for slot in (3, 4):                                   # slot 2 got no sample: never served
        item, _ = book.due(slot, slot)
        if item is not None:
            book.adopt(item)
        in_force[slot] = book.revision
    assert in_force == {0: 0, 1: 0, 3: 2, 4: 2}
    plant = RevisionsInForce(catch_up=False)              # the plant's grain refuses it at slot 3
    plant.offer(_rev(2, 2))
    item, refused = plant.due(3, 3)
    assert item is None and [r.revision for r in refused] == [2]


def test_reset_is_revision_zero_with_nothing_pending():
    book = RevisionsInForce(catch_up=True)
    book.offer(_rev(1, 3))
    book.adopt(_rev(1, 3))
    book.offer(_rev(2, 5))
    book.reset()
    assert (book.revision, book.pending) == (0, [])
