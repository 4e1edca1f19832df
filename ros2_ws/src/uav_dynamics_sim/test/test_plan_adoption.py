"""The plant's flight bookkeeping without a graph: revisions paired by stamp and adopted only at a
boundary not yet entered (else refused and counted), pacing at the real-time factor, lock-step."""
import threading
from types import SimpleNamespace

import numpy as np
import pytest

from isac_common.vehicle import VehicleParams
from uav_dynamics_sim.controller import CascadedPidTracker
from uav_dynamics_sim.flight_loop import BeamGate, Pacer, sample_due
from uav_dynamics_sim.plan_adoption import Adoptions, PlanIntake, ReadyRevision, RevisionIntake, boundary_position
from uav_dynamics_sim.reference import Reference


def _msg(rev, first, sec):
    return SimpleNamespace(revision=rev, first_slot=first, header=SimpleNamespace(stamp=SimpleNamespace(sec=sec,
                                                                                                      nanosec=0)))


def _ref(t0, t1, vx):
    t = np.linspace(t0, t1, 11)
    return Reference(t, np.c_[vx * t, 0 * t], np.c_[vx + 0 * t, 0 * t], np.zeros((11, 2)))


def test_initial_plan_flies_with_its_profile_or_alone_once_the_wait_is_over():
    now = [100.0]
    plan = PlanIntake(wait_s=10.0, clock=lambda: now[0])
    assert plan.take_profile(_msg(0, 0, sec=5)) is False        # a profile before any waypoints: held
    plan.take_waypoints(_msg(0, 0, sec=6))                      # waypoints of another stamp
    assert not plan.matched and plan.due() is None
    now[0] = 109.9
    assert plan.due() is None
    assert plan.take_profile(_msg(0, 0, sec=6)) is True         # their profile completes them
    wp, prof = plan.due()
    assert (wp.header.stamp.sec, prof.header.stamp.sec) == (6, 6)
    alone = PlanIntake(wait_s=10.0, clock=lambda: now[0])
    alone.take_waypoints(_msg(0, 0, sec=7))
    assert alone.due() is None
    now[0] = 120.0                                              # the wait is over: the waypoints fly alone
    wp, prof = alone.due()
    assert wp.header.stamp.sec == 7 and prof is None
    alone.state = 'flying'
    assert alone.due() is None and alone.take_profile(_msg(0, 0, sec=7)) is None   # ignored once flying


def test_a_revision_refused_says_so_in_its_log_line():
    intake = RevisionIntake()
    assert intake.ready('profile', _msg(1, 3, sec=7), None, True) is None
    with pytest.raises(ValueError, match=r'^plan revision refused: waypoints \(2, slot 3\) and profile'):
        intake.ready('waypoints', _msg(2, 3, sec=7), None, True)


def test_intake_pairs_by_stamp_in_either_order_and_refuses_disagreeing_pairs():
    intake = RevisionIntake(max_unpaired=2)
    assert intake.add('profile', _msg(1, 3, sec=7)) is None
    assert intake.add('waypoints', _msg(2, 4, sec=8)) is None          # another stamp: no pair
    wp, prof = intake.add('waypoints', _msg(1, 3, sec=7))
    assert (wp.revision, prof.revision, len(intake)) == (1, 1, 1)
    with pytest.raises(ValueError, match='disagree'):
        intake.add('profile', _msg(2, 5, sec=8))
    for sec in (10, 11, 12):                                           # unpaired leftovers are bounded
        intake.add('profile', _msg(3, 6, sec=sec))
    assert len(intake) == 2


@pytest.mark.parametrize('t_rel, expected', [(0.0, (0, 0)), (2.0, (1, 1)), (2.0 + 1e-12, (1, 1)),
                                             (2.01, (None, 2)), (3.99, (None, 2))])
def test_boundary_position(t_rel, expected):
    assert boundary_position(t_rel, 2.0) == expected


def test_revision_adopted_at_its_boundary_refused_once_it_is_entered():
    Ts = 2.0
    tracker = CascadedPidTracker(VehicleParams(), None, _ref(0.0, 20.0, 1.0))
    tracker._trim = 'stale'
    # at t = 5 s (inside slot 2): revision 2 (slot 1) is refused, revision 1 (slot 3) waits
    book = Adoptions()
    book.add(ReadyRevision(1, 3, _ref(6.0, 20.0, 2.0), None))
    book.add(ReadyRevision(2, 1, _ref(2.0, 20.0, 2.0), None))
    item, refused = book.due(5.0, Ts)
    assert item is None and [r.revision for r in refused] == [2] and book.refused == 1 and book.pending
    item, refused = book.due(6.0, Ts)                                 # exactly at tau_3
    assert item.revision == 1 and refused == [] and not book.pending
    assert book.adopt(tracker, item, Ts) == pytest.approx(6.0)
    assert book.revision == 1 and book.adopted == [(0, 0.0), (1, 6.0)] and tracker._trim is None
    # spliced (waypoints without attitude onto waypoints without attitude): old samples before 6 s, new after
    r = tracker.reference
    np.testing.assert_allclose(r.velocity[r.t < 6.0 - 1e-9, 0], 1.0)
    np.testing.assert_allclose(r.velocity[r.t >= 6.0 - 1e-9, 0], 2.0)
    # an older revision than the one in force is refused even before its boundary
    book.add(ReadyRevision(1, 8, _ref(16.0, 20.0, 2.0), None))
    assert [x.revision for x in book.due(7.0, Ts)[1]] == [1] and book.refused == 2


@pytest.mark.parametrize('bumpless', [True, False])
def test_a_switch_keeps_the_outer_loop_command_continuous(bumpless):
    """Bumpless adoption: the tracker flies reference A with a tracking error and a wound-up
    position integrator; at the switch to B (starting at the vehicle's state, another feed-forward
    acceleration) the outer loop's command a_ref + kp e + kd e_v + ki I (recomputed here from the
    gains) is the same before and after the switch -- the integrator took the jump (within its
    cap).  Without bumpless the integrator is kept as it was."""
    params = VehicleParams()
    t = np.linspace(0.0, 10.0, 101)
    a_ref = _ref(0.0, 10.0, 5.0)
    a_ref.data[:, 4:6] = [0.5, -0.2]                          # A's feed-forward acceleration
    a_ref._rows = a_ref.data.tolist()
    x = np.array([10.3, -0.4, 4.8, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])   # 0.3 m / 0.4 m off A at t = 2
    b_ref = Reference(t, np.c_[x[0] + 4.9 * (t - 2.0), x[1] + 0 * t], np.c_[4.9 + 0 * t, 0 * t],
                      np.c_[1.4 + 0 * t, -0.5 + 0 * t])
    tr = CascadedPidTracker(params, None, a_ref)
    g = tr.gains
    tr._ipos = [-0.6 / g.ki_pos, 0.5 / g.ki_pos]              # integrator share -0.6 / 0.5 m/s^2

    def command(ref):
        r = ref.sample(2.0)
        return np.array([r[4 + i] + g.kp_pos * (r[i] - x[i]) + g.kd_pos * (r[2 + i] - x[2 + i])
                         + g.ki_pos * tr._ipos[i] for i in range(2)])
    before = command(a_ref)
    ipos = list(tr._ipos)
    book = Adoptions()
    book.adopt(tr, ReadyRevision(1, 2, b_ref, None), 1.0, bumpless=bumpless)
    tr.compute(2.0, x)                                       # the first period of B
    e = [b_ref.sample(2.0)[i] - x[i] for i in range(2)]      # the integrator also integrates e * dt
    tr._ipos = [tr._ipos[i] - e[i] * tr.period for i in range(2)]
    if bumpless:
        np.testing.assert_allclose(command(tr.reference), before, atol=1e-9)
        assert np.all(np.abs(g.ki_pos * np.array(tr._ipos)) < g.i_pos_limit)   # within the cap here
    else:
        np.testing.assert_allclose(tr._ipos, ipos, atol=1e-12)


def test_pacer_sleeps_to_the_real_time_factor_and_reanchors_on_a_rate_change():
    wall = [100.0]
    slept = []

    def sleep(s):
        slept.append(s)
        wall[0] += s

    pacer = Pacer(2.0, clock=lambda: wall[0], sleep=sleep)
    pacer.start(10.0)
    pacer.wait(11.0)                       # 1 sim s at 2x: 0.5 wall s
    assert slept == [pytest.approx(0.5)]
    wall[0] += 3.0                         # the flight fell behind: no sleep, no catch-up burst later
    pacer.set_rate(1.0)
    pacer.wait(12.0)                       # re-anchored here: nothing owed
    pacer.wait(12.5)
    assert slept == [pytest.approx(0.5), pytest.approx(0.5)]
    pacer.set_rate(0.0)
    pacer.wait(100.0)                      # 0: as fast as possible
    assert len(slept) == 2


def test_beam_gate_releases_on_beams_and_flies_on_after_its_timeout():
    gate, stop = BeamGate(), threading.Event()
    threading.Timer(0.05, gate.release, args=(3,)).start()
    assert gate.wait(2, timeout_s=5.0, stop=stop) and gate.released == 3
    assert not gate.wait(4, timeout_s=0.05, stop=stop) and gate.released == 4


def test_samples_at_decimation_last_step_and_every_boundary():
    due = [k for k in range(1, 26) if sample_due(k, 25, 10, k / 8)]
    assert due == [8, 10, 16, 20, 24, 25]


def test_sample_and_status_messages_of_the_flown_state(params):
    """The samples carry the simulator's state and sim time; the rotors' xi^2 stay in [0, xi_max^2]
    (a demand of 50 U_max saturates them); the status mirrors the revision record."""
    pytest.importorskip('nav_msgs.msg')
    from uav_dynamics_sim.conversions import flight_status_msg, sample_msgs, stamp
    from uav_dynamics_sim.plant import PlantSimulator
    from uds_test_helpers import P2_X0
    sim = PlantSimulator(P2_X0, params, t0=0.0)
    clock, odom, control = sample_msgs(sim, 100.0)
    assert control is None and clock.clock == stamp(0.0) and odom.pose.pose.position.z == 100.0
    sim.step(u_override=[50.0 * u for u in params.u_max])
    clock, odom, control = sample_msgs(sim, 100.0)
    assert odom.header.stamp == clock.clock == control.header.stamp == stamp(sim.t)
    assert (odom.pose.pose.position.x, odom.twist.twist.linear.y) == (sim.x[0], sim.x[3])
    xi = np.asarray(control.rotor_speeds_squared)
    raw = sim.model.rotor_speeds_squared(sim.x, sim.last_applied)
    assert np.any(raw < 0.0) or np.any(raw > params.max_rotor_speed_squared)     # the clip is exercised
    assert np.all(xi >= 0.0) and np.all(xi <= params.max_rotor_speed_squared)
    record = SimpleNamespace(revision=2, adopted=[(0, 0.0), (2, 3.0)], refused=1)
    st = flight_status_msg('flying', 3.0, float('nan'), 'x', 10.0, record, sim)
    assert (st.plan_revision, list(st.adopted_revisions), list(st.adoption_times_s), st.revisions_refused) == \
        (2, [0, 2], [0.0, 3.0], 1)
    assert st.header.stamp == stamp(3.0) and st.horizon_s == 10.0 and st.saturation_time_s > 0


def test_completion_message_of_a_flown_flight():
    from uav_dynamics_sim.conversions import completion
    sim = SimpleNamespace(x=np.array([3.0, 4.0, 0.0]), saturation_time_s=0.25)
    record = SimpleNamespace(adopted=[(0, 0.0), (2, 3.0)], refused=1)
    err, text = completion(sim, np.array([0.0, 0.0]), 12.34, record)
    assert err == 5.0
    assert text == ('flight complete: final position error 5.000 m; rotors saturated 0.250 s; wall 12.3 s; '
                    'plan revisions adopted 1, refused 1')
