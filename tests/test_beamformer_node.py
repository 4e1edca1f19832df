"""Graph tests of the beamformer node (service + beams in force) and the sensing monitor."""
import math
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import Point

from graph import latched_qos

from paper_formulas import beams_gains, paper_rates  # noqa: E402

POSITIONS = [(450.0, 525.0), (500.0, 420.0), (550.0, 525.0)]


def start_beamformer(graph, **params):
    base = {'scenario': 'quick', 'workers': 2}
    base.update(params)
    return graph.run_node('beamformer', 'isac_beamformer', 'beamformer', node_name='isac_beamformer',
                          params=base, ready_services=['/isac_beamformer/solve'], timeout=120.0)


def solve(test_node, positions, **fields):
    from isac_msgs.srv import SolveBeamforming
    req = SolveBeamforming.Request(positions=[Point(x=x, y=y, z=100.0) for x, y in positions])
    for k, v in fields.items():
        setattr(req, k, v)
    return test_node.call(SolveBeamforming, '/isac_beamformer/solve', req, timeout=120.0)


def _beams(slot, scn):
    """(w (M, N), G_d (N, N)) of a SlotBeamforming message, decoded here from its row-major fields."""
    M, N = int(slot.num_users), int(slot.num_antennas)
    assert (M, N) == (scn.num_users, scn.num_antennas)
    w = (np.array(slot.w_real) + 1j * np.array(slot.w_imag)).reshape(M, N)
    gd = (np.array(slot.gd_real) + 1j * np.array(slot.gd_imag)).reshape(N, N)
    return w, gd


def odometry(t_plan, x, y):
    from nav_msgs.msg import Odometry
    m = Odometry()
    ns = int(round((t_plan + 1.0) * 1e9))
    m.header.stamp.sec, m.header.stamp.nanosec = ns // 10**9, ns % 10**9
    m.header.frame_id = 'map'
    m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z = x, y, 100.0
    return m


def test_service_answers_rejects_malformed_and_keeps_serving(graph, test_node):
    from isac_common.scenario import load_scenario
    from isac_msgs.msg import SlotBeamforming
    from isac_msgs.srv import SolveBeamforming
    start_beamformer(graph)
    resp = solve(test_node, POSITIONS)
    assert resp.success, resp.message
    assert [s.slot for s in resp.slots] == [0, 1, 2]
    scn = load_scenario('quick')
    for s, (x, y) in zip(resp.slots, POSITIONS):
        assert (s.uav_position.x, s.uav_position.y) == (x, y)
        assert len(s.w_real) == scn.num_users * scn.num_antennas and len(s.gd_real) == scn.num_antennas ** 2
        assert s.status == 'optimal'
        # the beams as received over the wire: constraints, and the reported rates and gains are
        # (11)-(12) of these beams (recomputed with the test's own formulas)
        w, gd = _beams(s, scn)
        power = np.sum(np.abs(w) ** 2) + np.trace(gd).real
        assert power <= scn.p_max_w * (1 + 1e-6)
        gains = beams_gains((x, y), w, gd, scn)
        assert np.min(gains / scn.gain_thresholds_w) >= 1 - 1e-6
        np.testing.assert_allclose(s.target_gains_w, gains, rtol=1e-9)
        rates = paper_rates((x, y), w, gd, scn)
        np.testing.assert_allclose(s.user_rates, rates, rtol=1e-9, atol=1e-12)
        assert s.weighted_sum_rate == pytest.approx(float(rates @ scn.user_weights), rel=1e-9)
        assert s.weighted_sum_rate > 0

    r = test_node.call(SolveBeamforming, '/isac_beamformer/solve', SolveBeamforming.Request())
    assert not r.success and 'no positions' in r.message
    r = solve(test_node, [(float('nan'), 1.0)])
    assert not r.success and 'not finite' in r.message
    r = solve(test_node, POSITIONS, warm_start=[SlotBeamforming(num_antennas=3, num_users=1, w_real=[1.0])] * 3)
    assert not r.success and 'warm_start 0' in r.message
    r = solve(test_node, POSITIONS[:1], slot_start_s=[0.0, 1.0])
    assert not r.success and 'slot_start_s' in r.message
    # per-slot users (issue 26): the users where each slot says they are, one absent in slot 1;
    # every reply slot's rates are (11) of its beams at that slot's users (the test's formula)
    import dataclasses
    rng = np.random.default_rng(11)
    moved = [scn.users + rng.uniform(-30.0, 30.0, scn.users.shape) for _ in POSITIONS]
    weights = np.ones((len(POSITIONS), scn.num_users))
    weights[1, 4] = 0.0
    per_slot = solve(test_node, POSITIONS, slot_users=[Point(x=x, y=y) for u in moved for x, y in u],
                     slot_user_weights=weights.ravel().tolist())
    assert per_slot.success, per_slot.message
    for k, (s, (x, y)) in enumerate(zip(per_slot.slots, POSITIONS)):
        w, gd = _beams(s, scn)
        rates = paper_rates((x, y), w, gd, dataclasses.replace(scn, users=moved[k]))
        np.testing.assert_allclose(s.user_rates, rates, rtol=1e-9, atol=1e-12)
        assert s.weighted_sum_rate == pytest.approx(float(rates @ weights[k]), rel=1e-9)
        assert not np.allclose(s.user_rates, resp.slots[k].user_rates, rtol=1e-3)   # not the scenario's solve
        assert np.min(beams_gains((x, y), w, gd, scn) / scn.gain_thresholds_w) >= 1 - 1e-6
    assert np.all(_beams(per_slot.slots[1], scn)[0][4] == 0) and per_slot.slots[1].user_rates[4] == 0
    for fields, what in ((dict(slot_users=[Point()] * (scn.num_users - 1)), 'slot_users'),
                         (dict(slot_user_weights=[0.0] * scn.num_users), 'no user present'),
                         (dict(slot_target_counts=[2], slot_targets=[Point()], slot_target_thresholds_w=[1e-9]),
                          'slot_targets'),
                         (dict(slot_target_counts=[1], slot_targets=[Point()],
                               slot_target_thresholds_w=[float('nan')]), 'slot_target_thresholds_w')):
        r = solve(test_node, POSITIONS[:1], **fields)
        assert not r.success and what in r.message, (what, r.message)
    # still serving; warm-started from its own answer the SCA starts there and never loses rate
    again = solve(test_node, POSITIONS[:1], warm_start=[resp.slots[0]])
    assert again.success and again.slots[0].status == 'optimal'
    assert again.slots[0].weighted_sum_rate >= resp.slots[0].weighted_sum_rate * (1 - 1e-7)


@pytest.mark.parametrize('mode', ['planned', 'online'])
def test_beams_in_force_and_sensing_monitor(graph, test_node, mode):
    from isac_common.scenario import load_scenario
    from isac_msgs.msg import BeamformingSchedule, BeamPatternGain, CommRates, SlotBeamforming
    from nav_msgs.msg import Odometry
    scn = load_scenario('quick')
    bf = start_beamformer(graph, beam_mode=mode)
    graph.run_node('monitor', 'isac_beamformer', 'sensing_monitor', node_name='sensing_monitor',
                   params={'scenario': 'quick'}, ready_nodes=['sensing_monitor'],
                   ready_topics=['/isac/sensing/beam_pattern_gain'])
    path = [(450.0 + 10.0 * n, 525.0) for n in range(scn.num_slots)]
    plan = solve(test_node, path)
    assert plan.success, plan.message
    in_force = test_node.collect(SlotBeamforming, '/isac/beamforming', qos=100)
    gains = test_node.collect(BeamPatternGain, '/isac/sensing/beam_pattern_gain', qos=100)
    rates = test_node.collect(CommRates, '/isac/comm/rates', qos=100)
    pub_plan = test_node.publisher(BeamformingSchedule, '/isac/plan/beamforming', latched_qos())
    pub_plan.publish(BeamformingSchedule(scheme='P2', slots=plan.slots))
    pub_odom = test_node.publisher(Odometry, '/uav/odometry', 100)
    test_node.wait_for_subscribers('/uav/odometry', 2)
    bf.wait_for_output('beamforming plan received', timeout=20.0)   # before any odometry
    dur = scn.slot_duration_s
    offsets = [(2.0, 1.0), (-1.0, 3.0), (0.5, 0.5)]   # measured position off the plan
    for n in range(3):
        x, y = path[n][0] + offsets[n][0], path[n][1] + offsets[n][1]
        pub_odom.publish(odometry(n * dur, x, y))
        got = test_node.next(in_force, 60.0, f'beams of slot {n}', lambda m, n=n: m.slot == n)
        assert got.slot_start_s == pytest.approx(n * dur) and got.slot_end_s == pytest.approx((n + 1) * dur)
        if mode == 'planned':
            assert got.status == 'planned'
            assert list(got.w_real) == list(plan.slots[n].w_real)
        else:
            assert got.status == 'optimal'
            assert (got.uav_position.x, got.uav_position.y) == (x, y)
        g = test_node.next(gains, 30.0, f'gains at slot {n}', lambda m, n=n: m.slot == n)
        r = test_node.next(rates, 30.0, f'rates at slot {n}', lambda m, n=n: m.slot == n)
        # the monitor's gains (12) and rates (11) at the measured position, recomputed here from
        # the beams in force with the test's own formulas (not the product's channel module)
        w, gd = _beams(got, scn)
        expect = beams_gains((x, y), w, gd, scn)
        np.testing.assert_allclose(g.gains_w, expect, rtol=1e-9)
        assert g.violated == bool(np.any(expect < scn.gain_thresholds_w))
        assert g.min_margin_db == pytest.approx(10 * math.log10(np.min(expect / scn.gain_thresholds_w)), rel=1e-9)
        expect_r = paper_rates((x, y), w, gd, scn)
        np.testing.assert_allclose(r.user_rates, expect_r, rtol=1e-9, atol=1e-12)
        assert r.weighted_sum_rate == pytest.approx(float(expect_r @ scn.user_weights), rel=1e-9)
        if mode == 'online':   # re-solved at the measured position: its own rate is reproduced
            assert r.weighted_sum_rate == pytest.approx(got.weighted_sum_rate, rel=1e-6)
    test_node.node.destroy_publisher(pub_plan)
    test_node.node.destroy_publisher(pub_odom)


def test_request_gain_margin_is_the_design_margin_of_a_slot_path(graph, test_node, tmp_path):
    """A slot path where (12) binds (quick scenario at -20 dBm): with the request's gain_margin
    0.12 (the planner's, e.g. the online mission's) every point of the path gets
    Theta_r >= 1.12 Theta_th; without it the server's default margin (2e-3) is the design level.
    Gains recomputed here from the beams on the wire."""
    import yaml
    from isac_common.scenario import load_scenario
    from isac_common.units import dbm_to_w
    scn = load_scenario('quick').with_threshold(dbm_to_w(-20.0))
    path_file = tmp_path / 'quick_m20.yaml'
    path_file.write_text(yaml.safe_dump(scn.to_dict(), sort_keys=False))
    start_beamformer(graph, scenario=str(path_file))
    path = [(450.0 + 3.0 * k, 525.0) for k in range(5)]
    ratios = {}
    for margin in (0.12, -1.0):
        resp = solve(test_node, path, positions_per_slot=len(path), gain_margin=margin)
        assert resp.success and len(resp.slots) == 1, resp.message
        w, gd = _beams(resp.slots[0], scn)
        ratios[margin] = min(float(np.min(beams_gains(p, w, gd, scn) / scn.gain_thresholds_w)) for p in path)
    assert ratios[0.12] >= 1.12 * (1 - 1e-6), ratios
    assert ratios[-1.0] < 1.05, ratios          # (12) binds here: the margin is what lifts it
    r = solve(test_node, path, positions_per_slot=len(path), gain_margin=float('nan'))
    assert not r.success and 'gain_margin' in r.message


def test_online_beams_serve_the_users_where_their_reports_put_them(graph, test_node):
    """beam_mode online with user reports (isac/users from a test-owned publisher): the beams of
    slot 0 are designed for the reported, moved users (one reported absent: no beam; a report
    received later in sim time is not used yet), and serve
    them better than the plan's beams for the scenario's positions at the same UAV position.  The
    sensing monitor, given the ground truth (isac/world/users), measures the rates at the true
    positions (the absent user: 0).  Rates recomputed with the test's own formulas."""
    import dataclasses
    from geometry_msgs.msg import Vector3
    from isac_common.scenario import load_scenario
    from isac_msgs.msg import BeamformingSchedule, CommRates, SlotBeamforming, UserPositions, UserReport, UserReports
    from nav_msgs.msg import Odometry
    scn = load_scenario('quick')
    bf = start_beamformer(graph, beam_mode='online')
    mon = graph.run_node('monitor', 'isac_beamformer', 'sensing_monitor', node_name='sensing_monitor',
                         params={'scenario': 'quick'}, ready_nodes=['sensing_monitor'],
                         ready_topics=['/isac/comm/rates'])
    path = [(450.0 + 10.0 * n, 525.0) for n in range(scn.num_slots)]
    plan = solve(test_node, path)
    assert plan.success, plan.message
    moved = scn.users + np.array([25.0, -20.0])
    gone = 2
    in_force = test_node.collect(SlotBeamforming, '/isac/beamforming', qos=100)
    rates = test_node.collect(CommRates, '/isac/comm/rates', qos=100)
    pub_plan = test_node.publisher(BeamformingSchedule, '/isac/plan/beamforming', latched_qos())
    pub_plan.publish(BeamformingSchedule(scheme='P2', slots=plan.slots))
    bf.wait_for_output('beamforming plan received', timeout=20.0)
    pub_rep = test_node.publisher(UserReports, '/isac/users', 100)
    pub_truth = test_node.publisher(UserPositions, '/isac/world/users', 100)
    test_node.wait_for_subscribers('/isac/users', 1)
    test_node.wait_for_subscribers('/isac/world/users', 1)
    stamp = odometry(0.0, 0.0, 0.0).header.stamp        # plan time 0 (sim time 1 s)
    reports = UserReports(reports=[UserReport(user_id=m, present=m != gone, report_stamp=stamp,
                                              position=Point(x=x, y=y), covariance=[4.0, 0.0, 0.0, 4.0])
                                   for m, (x, y) in enumerate(moved)])
    reports.header.stamp = stamp
    pub_rep.publish(reports)
    # received "later" in sim time (plan time 5 s: the users back at the take-off positions): held
    # until the flight gets there, so not in slot 0's beams however early it reached the node
    later = odometry(5.0, 0.0, 0.0).header.stamp
    back = UserReports(reports=[UserReport(user_id=m, present=True, report_stamp=later, position=Point(x=x, y=y),
                                           covariance=[4.0, 0.0, 0.0, 4.0]) for m, (x, y) in enumerate(scn.users)])
    back.header.stamp = later
    pub_rep.publish(back)
    truth = UserPositions(user_ids=list(range(scn.num_users)), present=[m != gone for m in range(scn.num_users)],
                          positions=[Point(x=x, y=y) for x, y in moved],
                          velocities=[Vector3() for _ in moved])
    truth.header.stamp = stamp
    pub_truth.publish(truth)
    bf.wait_for_output('user reports received', timeout=20.0)
    mon.wait_for_output('ground truth of the users received', timeout=20.0)
    pub_odom = test_node.publisher(Odometry, '/uav/odometry', 100)
    test_node.wait_for_subscribers('/uav/odometry', 2)
    x, y = path[0]
    pub_odom.publish(odometry(0.0, x, y))
    got = test_node.next(in_force, 60.0, 'online beams of slot 0', lambda m: m.slot == 0)
    assert got.status == 'optimal', got.message
    w, gd = _beams(got, scn)
    assert np.all(w[gone] == 0)
    here = dataclasses.replace(scn, users=moved)
    present = np.arange(scn.num_users) != gone
    online = paper_rates((x, y), w, gd, here) * present
    w_plan, gd_plan = _beams(plan.slots[0], scn)
    stale = paper_rates((x, y), w_plan, gd_plan, here) * present
    assert online @ scn.user_weights > 1.2 * (stale @ scn.user_weights), (online, stale)
    np.testing.assert_allclose(got.user_rates, online, rtol=1e-9, atol=1e-12)
    assert np.min(beams_gains((x, y), w, gd, scn) / scn.gain_thresholds_w) >= 1 - 1e-6
    r = test_node.next(rates, 30.0, 'rates of slot 0', lambda m: m.slot == 0)
    np.testing.assert_allclose(r.user_rates, online, rtol=1e-9, atol=1e-12)   # measured at the truth
    assert r.user_rates[gone] == 0.0
    for p in (pub_plan, pub_rep, pub_truth, pub_odom):
        test_node.node.destroy_publisher(p)
