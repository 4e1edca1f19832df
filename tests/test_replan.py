"""Graph test of receding-horizon replanning (planner ``replan: receding``): a strong constant wind
pushes the vehicle off its plan on the quick scenario (P1).

One plan, two plants flying it at the same time at half real time (real_time_factor 0.5, no
lock-step: a replan has two wall seconds per slot of plan time) with the same wind and seed:
``plant`` follows the planner's revisions (the planner replans from its odometry), ``plant_ol``
(its topics remapped under /ol) flies the initial plan only (``follow_revisions`` false, the
open-loop reference).  The second replan attempt is made to miss its deadline (test parameters
``replan_extra_delay_s`` = 2 slots of plan time / ``replan_delay_attempt`` = 2): it is held until
the vehicle is two slots further, so it is late on any machine, and its lateness is asserted in
plan time (the vehicle's time in its report), not as a wall-clock latency.

Checked: the plan revision increases; every revision the plant adopts is adopted at its own first
slot's start boundary (FlightStatus adoption record; none later); the late replan is counted
'late', is never published (no plan message for its first slot) and no revision is adopted at its
boundary -- the old plan stayed in force; the replans estimate the wind (``replan_disturbance``
auto = estimate for P1) as the plant's force / mass; the replanning flight ends closer to p_F than
the open-loop flight, by at least half. Both plants fly with an integrator cap of 3 m/s^2
(``tracker.i_pos_limit``), below the wind's push: the mission's 8 m/s^2 holds this wind open loop
(0.037 m), and the test is of what replanning adds where the tracker alone cannot (measured
0.046 m against 0.260 m with the plan-time hold, whose late replan also skips the next boundary;
0.022 m with the former wall-clock delay; before the tracker retune 0.029-0.035 m against 0.397 m).
"""
import re

import numpy as np
import pytest

from graph import ISAC, latched_qos, write_params

WIND = [14.0, -10.0]          # N on the 3 kg vehicle: ~4.7 / 3.3 m/s^2 steady push
I_POS_LIMIT = 3.0             # m/s^2: the plants' integrator cap (ROS parameter tracker.i_pos_limit)


def test_receding_replans_adopted_at_boundaries_late_one_dropped_and_wind_rejected(graph, test_node):
    from isac_common.scenario import load_scenario
    from isac_msgs.msg import FlightStatus, PlannerStatus, Waypoints
    scn = load_scenario('quick')
    Ts = scn.slot_duration_s
    status = test_node.collect(PlannerStatus, '/isac/planner/status', qos=500)
    waypoints = test_node.collect(Waypoints, '/isac/plan/waypoints', qos=latched_qos())
    flight = test_node.collect(FlightStatus, '/uav/flight_status', qos=latched_qos())
    flight_ol = test_node.collect(FlightStatus, '/ol/uav/flight_status', qos=latched_qos())
    plant_params = {'scenario': 'quick', 'real_time_factor': 0.5, 'lock_step': False,
                    'wind_force_n': WIND, 'seed': 3, 'profile_wait_s': 30.0,
                    # a tracker whose integrator cannot hold this wind (the mission's cap, 8 m/s^2, can)
                    'tracker.i_pos_limit': I_POS_LIMIT}
    graph.run_node('plant', 'uav_dynamics_sim', 'plant', node_name='plant', params=plant_params,
                   ready_nodes=['plant'], ready_topics=['/uav/flight_status'], timeout=90.0)
    ol_params = write_params(graph.tmpdir, 'plant_ol', dict(plant_params, follow_revisions=False))
    graph.start('plant_ol', [ISAC, 'run', 'uav_dynamics_sim', 'plant', '--ros-args', '-r', '__node:=plant_ol',
                             '-r', '/clock:=/ol/clock', '-r', '/uav/odometry:=/ol/uav/odometry',
                             '-r', '/uav/control:=/ol/uav/control', '-r', '/uav/flight_status:=/ol/uav/flight_status',
                             '--params-file', str(ol_params)],
                ros_args=False, ready_nodes=['plant_ol'], ready_topics=['/ol/uav/flight_status'], timeout=90.0)
    planner = graph.run_node('planner', 'isac_planner', 'planner', node_name='planner',
                             params={'scenario': 'quick', 'scheme': 'P1', 'use_beamformer_service': False,
                                     'max_outer_iterations': 1, 'sqp_maxiter': 30, 'workers': 1,
                                     'replan': 'receding', 'replan_extra_delay_s': 2.0 * Ts,
                                     # short windows (rejoin the nominal plan), cheap replans: in time on a
                                     # loaded machine too
                                     'replan_horizon_slots': 3, 'replan_sqp_maxiter': 5,
                                     'replan_delay_attempt': 2},
                             ready_nodes=['planner'], timeout=90.0)
    done = test_node.next(status, 600.0, 'plan', lambda m: m.phase in ('done', 'failed'))
    assert done.phase == 'done', done.message
    final = test_node.next(flight, 120.0, 'complete flight', lambda m: m.state in ('complete', 'aborted'))
    final_ol = test_node.next(flight_ol, 120.0, 'complete open-loop flight',
                              lambda m: m.state in ('complete', 'aborted'))
    assert final.state == 'complete' and final_ol.state == 'complete', (final.message, final_ol.message)
    planner.wait_for_output('replan for slot', timeout=30.0)

    replans, rescues = [], []
    while not status.empty():
        m = status.get()
        if m.phase == 'rescue':
            rescues.append(m)
        elif m.replan_outcome:
            replans.append(m)
    # this wind leaves the plan 0.3-0.4 m behind, far below rescue_tracking_error_m: no rescue
    assert rescues == [], [m.message for m in rescues]
    outcomes = [(m.replan_first_slot, m.replan_outcome) for m in replans]
    assert len(replans) >= 3, outcomes
    late = replans[1]                                     # the delayed attempt
    assert late.replan_outcome == 'late', outcomes
    assert late.replans_late >= 1
    late_slot = late.replan_first_slot
    # held two slots of plan time past its measurement (in slot late_slot - 1): the vehicle was
    # at least one slot past the boundary it was for
    at = float(re.search(r'vehicle at t = ([-\d.]+) s', late.message).group(1))
    assert at >= (late_slot + 1) * Ts - 1e-6, (at, late_slot, late.message)
    adopted = [m for m in replans if m.replan_outcome == 'adopted']
    assert len(adopted) >= 1, outcomes
    revs = [m.revision for m in adopted]
    assert revs == list(range(1, len(revs) + 1))          # each adopted replan: the next revision
    # published revisions: each with its first slot, never the late one
    published = []
    while not waypoints.empty():
        w = waypoints.get()
        if w.revision > 0:
            published.append((w.revision, w.first_slot))
            assert w.t[0] == pytest.approx(w.first_slot * Ts)
    assert published and all(f != late_slot for _, f in published)
    first_of = dict(published)
    # the plant: revisions increase, each adopted exactly at the start of its own first slot
    rev_times = list(zip(final.adopted_revisions, final.adoption_times_s))
    assert rev_times[0] == (0, 0.0)
    assert len(rev_times) >= 2, final.message
    assert [r for r, _ in rev_times] == sorted(r for r, _ in rev_times)
    for r, t in rev_times[1:]:
        assert t == pytest.approx(first_of[r] * Ts, abs=1e-9), (r, t, first_of[r])
    assert all(abs(t - late_slot * Ts) > 1e-6 for _, t in rev_times)       # the old plan stayed in force
    assert final.plan_revision == rev_times[-1][0]
    # the open-loop plant flew revision 0 only
    assert list(final_ol.adopted_revisions) == [0]
    # the wind estimated from the odometry (the revisions after the first slot of odometry)
    est = [re.search(r'external acceleration \(([-\d.]+), ([-\d.]+)\)', m.message) for m in adopted]
    est = [np.array([float(e.group(1)), float(e.group(2))]) for e in est if e]
    assert est, [m.message for m in adopted]
    mass = scn.vehicle_params().mass
    # within 0.5 m/s^2 (1.5 N, below the observer's claimed 1-sigma of ~2.4 N per axis): the
    # planner reads odometry newest-sample-only (LATEST_QOS), so on a loaded machine the observer
    # skips samples and its estimate is coarser (measured 0.21 m/s^2 off in a fresh-clone run at
    # load ~3; ~0.01 idle). A replanner ignoring the estimate (0) or mis-signing it fails by ~3-5.
    for a in est:
        np.testing.assert_allclose(a, np.array(WIND) / mass, atol=0.5)
    # Final error: the open-loop PID cannot hold this wind (5.8 m/s^2 beyond its integrator's
    # 3 m/s^2 cap: a steady lag); the replans' feed-forward counters the estimated wind and
    # the plant's bumpless switch hands the integrator's share over to it.
    print(f'replan final error {final.final_position_error_m:.3f} m, open loop '
          f'{final_ol.final_position_error_m:.3f} m; replans {outcomes}')
    assert final.final_position_error_m < 0.5 * final_ol.final_position_error_m, \
        (final.final_position_error_m, final_ol.final_position_error_m, outcomes)


def test_rescue_replans_adopted_within_two_slots_of_their_trigger(graph, test_node):
    """The rescue re-plan in the graph: the same wind and integrator cap (a steady 0.3-0.4 m lag),
    no routine windows (``replan_min_window_slots`` 10), ``rescue_tracking_error_m`` 0.2 m so that
    the lag triggers it.  At least one rescue is adopted; every adopted one exactly at its first
    slot's boundary in the plant's record, one or two slots after the slot it was triggered in
    (PlannerStatus phase rescue: outer_iteration = the trigger's slot; FlightStatus: the adoption
    record); one the planner published that reached the plant late is refused whole and counted.  A rescue that misses both boundaries is 'late' (seen once, the first one, at load 12:
    the remainder solve shares the 2 cores), never failed."""
    from isac_common.scenario import load_scenario
    from isac_msgs.msg import FlightStatus, PlannerStatus
    scn = load_scenario('quick')
    Ts = scn.slot_duration_s
    status = test_node.collect(PlannerStatus, '/isac/planner/status', qos=500)
    flight = test_node.collect(FlightStatus, '/uav/flight_status', qos=latched_qos())
    graph.run_node('plant', 'uav_dynamics_sim', 'plant', node_name='plant',
                   params={'scenario': 'quick', 'real_time_factor': 0.5, 'lock_step': False,
                           'wind_force_n': WIND, 'seed': 3, 'profile_wait_s': 30.0,
                           'tracker.i_pos_limit': I_POS_LIMIT},
                   ready_nodes=['plant'], ready_topics=['/uav/flight_status'], timeout=90.0)
    graph.run_node('planner', 'isac_planner', 'planner', node_name='planner',
                   params={'scenario': 'quick', 'scheme': 'P1', 'use_beamformer_service': False,
                           'max_outer_iterations': 1, 'sqp_maxiter': 30, 'workers': 1,
                           'replan': 'receding', 'replan_min_window_slots': 10, 'replan_sqp_maxiter': 5,
                           'rescue_tracking_error_m': 0.2},
                   ready_nodes=['planner'], timeout=90.0)
    done = test_node.next(status, 600.0, 'plan', lambda m: m.phase in ('done', 'failed'))
    assert done.phase == 'done', done.message
    final = test_node.next(flight, 120.0, 'complete flight', lambda m: m.state in ('complete', 'aborted'))
    assert final.state == 'complete', final.message
    rescues = []
    while not status.empty():
        m = status.get()
        assert m.phase != 'replanning', m.message           # no routine window
        if m.phase == 'rescue':
            rescues.append(m)
    text = [(m.outer_iteration, m.replan_first_slot, m.replan_outcome, m.message) for m in rescues]
    print('rescues', text)
    triggers = [m for m in rescues if m.replan_outcome == 'triggered']
    adopted = [m for m in rescues if m.replan_outcome == 'adopted']
    assert triggers and adopted, text
    assert all(m.replan_outcome in ('triggered', 'adopted', 'late') for m in rescues), text
    adoption = dict(zip(final.adopted_revisions, final.adoption_times_s))
    # The plant is the authority on adoption: the planner's 'adopted' says it published before its
    # deadline (deadline_margin_s of sim time ahead of the boundary, as its newest odometry shows it);
    # on a loaded machine (real-time plant, no lock-step) the revision can still reach the plant after
    # the boundary, which then refuses it whole and counts it (revisions_refused; the plan in force
    # stays). Seen once in a suite run at load ~5: revision 2 of 3 refused, 1 and 3 adopted.
    for m in adopted:
        assert 1 <= m.replan_first_slot - m.outer_iteration <= 2, text
        if m.revision in adoption:
            assert adoption[m.revision] == pytest.approx(m.replan_first_slot * Ts, abs=1e-9), (m.revision, adoption)
    flown = [m for m in adopted if m.revision in adoption]
    assert flown, (text, adoption)                                   # at least one rescue flown
    assert len(adopted) - len(flown) <= final.revisions_refused, (text, adoption, final.revisions_refused)
    assert set(adoption) == {0} | {m.revision for m in flown}, (adoption, text)   # nothing else adopted
    print('rescue trigger -> adoption [slots]', [m.replan_first_slot - m.outer_iteration for m in flown],
          'latency [s]', [round(m.replan_latency_s, 3) for m in flown], 'refused', final.revisions_refused)
