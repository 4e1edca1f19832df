import math

import numpy as np
import pytest

from uav_dynamics_sim.integrate import rollout
from uav_dynamics_sim.models import SixDofModel
from uav_dynamics_sim.tracker import (CascadedPidTracker, Disturbances, FeedForward, PlantSimulator, Reference,
                                      TrackerGains, circle_reference, corner_reference, plan_from_profile,
                                      simulate_tracking, trim_attitude)
from isac_common.vehicle import VehicleParams

from uds_test_helpers import P2_X0, smooth_controls


@pytest.fixture(scope='module')
def open_loop_plan():
    """Random doublet controls within bounds from the P2 initial state, 10 s, 20 slots."""
    params = VehicleParams()
    U = smooth_controls(np.random.default_rng(21), 20)
    assert np.all(np.abs(U) <= np.array(params.u_max))
    ro = rollout(SixDofModel(params), P2_X0, U, 0.5, 50)
    assert np.abs(ro.x[:, 4:6]).max() > 0.3          # a real manoeuvre, not a straight line
    return params, U, ro


def test_trim_attitude_inverts_translational_rows(params):
    m = SixDofModel(params)
    rng = np.random.default_rng(20)
    n = 30
    acc = rng.uniform(-8, 8, (n, 2))
    vel = rng.uniform(-25, 25, (n, 2))
    yaw = rng.uniform(-3, 3, n)
    roll, pitch, lim = trim_attitude(acc, vel, yaw, params)
    assert not lim.any()
    x = np.column_stack([np.zeros((n, 2)), vel, roll, pitch, yaw, np.zeros((n, 3))])
    np.testing.assert_allclose(m.f(x, np.zeros(3))[:, 2:4], acc, atol=1e-10)
    # tilt limit: |b| <= g tan(max_tilt) scales the demand back, keeping its direction
    r2, p2, lim2 = trim_attitude([[200.0, 0.0]], [[0.0, 0.0]], 0.0, params, max_tilt=1.0)
    assert lim2[0] and p2[0] == pytest.approx(1.0) and r2[0] == pytest.approx(0.0, abs=1e-15)


def test_feedforward_exact_replay_has_zero_correction(open_loop_plan):
    params, U, ro = open_loop_plan
    ff, plan = plan_from_profile(ro.slot_times, U, P2_X0, params)
    log = simulate_tracking(P2_X0, 10.0, plan, params=params, feedforward=ff)
    assert log.t[-1] == pytest.approx(10.0)
    assert np.all(log.correction == 0.0)
    np.testing.assert_array_equal(log.u, ro.u_of_step)
    np.testing.assert_array_equal(log.x, ro.x)


def test_feedforward_tracks_open_loop_trajectory_within_1cm(open_loop_plan):
    """Plan integrated with a 5x coarser step than the plant: the PID corrects the mismatch."""
    params, U, ro = open_loop_plan
    ff, plan = plan_from_profile(ro.slot_times, U, P2_X0, params, integration_step_s=0.05)
    log = simulate_tracking(P2_X0, 10.0, plan, params=params, feedforward=ff)
    assert np.abs(log.correction).max() > 0.0        # the corrections are really active
    assert log.position_error.max() < 0.01
    # and against the fine open-loop truth itself
    assert np.hypot(*(log.x[:, :2] - ro.x[:, :2]).T).max() < 0.01


def test_feedforward_rejects_initial_offset(open_loop_plan):
    params, U, ro = open_loop_plan
    ff, plan = plan_from_profile(ro.slot_times, U, P2_X0, params)
    x0 = P2_X0 + np.r_[0.5, -0.5, 0.3, 0, 0, 0, 0, 0, 0, 0]
    log = simulate_tracking(x0, 10.0, plan, params=params, feedforward=ff)
    e = log.position_error
    assert e[0] == pytest.approx(math.hypot(0.5, 0.5))
    assert e[-100:].max() < 0.05


def test_pid_tracks_circle(params):
    ref = circle_reference(150.0, 20.0, 20.0, center=(500.0, 500.0), params=params)
    log = simulate_tracking(ref.state6(0.0), 20.0, ref, params=params)
    assert not np.isnan(log.x).any()
    assert log.rms_position_error < 1.0
    # it really went around: 20 s at 20 m/s on r = 150 m is 2.67 rad of arc
    ang = np.unwrap(np.arctan2(log.x[:, 1] - 500, log.x[:, 0] - 500))
    assert ang[-1] - ang[0] == pytest.approx(20.0 * 20.0 / 150.0, rel=0.01)
    assert np.all(log.feasible)


def test_pid_tracks_circle_from_an_offset_without_attitude_reference(params):
    """Reference without attitude (as a 3-DoF / P0 plan gives): trim attitude is derived internally."""
    full = circle_reference(150.0, 20.0, 20.0, params=params)
    ref = Reference(full.t, full.position, full.velocity, full.acceleration)
    x0 = full.state6(0.0)
    x0[:2] += (3.0, -2.0)
    log = simulate_tracking(x0, 20.0, ref, params=params)
    assert log.position_error[-500:].max() < 0.5


def test_corner_at_30mps_saturates_and_overshoots(params):
    ref = corner_reference(30.0, 150.0, 300.0, params=params)
    log = simulate_tracking(ref.state6(0.0), 15.0, ref, params=params)
    assert np.all(np.isfinite(log.x)) and np.all(np.isfinite(log.u))
    assert log.saturated[:, :2].any() and log.tilt_limited.any()
    assert np.all(np.abs(log.u) <= np.array(params.u_max))
    before = log.t < 5.0
    assert log.position_error[before].max() < 0.01           # straight leg at trim: exact
    overshoot = log.x[:, 0].max() - 150.0                    # beyond the second leg's line x = 150
    assert 2.0 < overshoot < 60.0
    assert np.abs(log.x[-100:, 0] - 150.0).max() < 2.0       # settles back onto the second leg
    assert np.abs(log.x[:, 4:6]).max() <= TrackerGains().max_tilt_rad + 0.05


def test_plant_simulator_step_by_step_equals_helper(params):
    ref = circle_reference(150.0, 20.0, 2.0, params=params)
    a = simulate_tracking(ref.state6(0.0), 2.0, ref, params=params)
    sim = PlantSimulator(ref.state6(0.0), params, CascadedPidTracker(params, reference=ref))
    for _ in range(200):
        sim.step()
    b = sim.log()
    assert sim.t == pytest.approx(2.0)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)


def test_numpy_and_numba_plants_agree(params):
    ref = circle_reference(150.0, 20.0, 3.0, params=params)
    a = simulate_tracking(ref.state6(0.0), 3.0, ref, params=params, backend='numpy')
    b = simulate_tracking(ref.state6(0.0), 3.0, ref, params=params)
    np.testing.assert_allclose(a.x, b.x, rtol=1e-11, atol=1e-9)


def test_disturbances_seeded_and_rejected(params):
    ref = circle_reference(150.0, 20.0, 10.0, params=params)
    d = Disturbances(wind_force_n=(3.0, -2.0), gust_std_n=1.0, odom_pos_std_m=0.02, odom_vel_std_mps=0.02,
                     motor_tau_s=0.02, seed=7)
    a = simulate_tracking(ref.state6(0.0), 10.0, ref, params=params, disturbances=d)
    b = simulate_tracking(ref.state6(0.0), 10.0, ref, params=params, disturbances=d)
    c = simulate_tracking(ref.state6(0.0), 10.0, ref, params=params,
                          disturbances=Disturbances(**{**d.__dict__, 'seed': 8}))
    assert a.x.tobytes() == b.x.tobytes()                      # reproducible
    assert not np.array_equal(a.x, c.x)                        # the seed matters
    clean = simulate_tracking(ref.state6(0.0), 10.0, ref, params=params)
    assert a.rms_position_error > 10 * clean.rms_position_error  # the disturbances act ...
    assert a.rms_position_error < 1.0                          # ... and are rejected
    assert not np.array_equal(a.u, a.u_applied)                # motor lag active


def test_constant_wind_removed_by_integral(params):
    ref = circle_reference(150.0, 20.0, 30.0, params=params)
    d = Disturbances(wind_force_n=(6.0, 0.0))
    on = simulate_tracking(ref.state6(0.0), 30.0, ref, params=params, disturbances=d)
    off = simulate_tracking(ref.state6(0.0), 30.0, ref, params=params, disturbances=d,
                            gains=TrackerGains(ki_pos=0.0))
    assert on.position_error[-500:].max() < 0.5 * off.position_error[-500:].max()


def test_input_validation(params):
    with pytest.raises(ValueError, match='kp_pos'):
        TrackerGains(kp_pos=-1)
    with pytest.raises(ValueError, match='bogus'):
        TrackerGains.from_dict({'bogus': 1})
    with pytest.raises(ValueError, match='wind_force_n'):
        Disturbances(wind_force_n=(1.0,))
    with pytest.raises(ValueError, match='strictly increasing'):
        Reference([0.0, 0.0], np.zeros((2, 2)))
    with pytest.raises(ValueError, match='values'):
        FeedForward([0, 0.5, 1.0], np.zeros((3, 3)))
    with pytest.raises(ValueError, match='multiple'):
        plan_from_profile([0, 0.505], np.zeros((1, 3)), P2_X0, params)
    with pytest.raises(ValueError, match='feed-forward'):
        CascadedPidTracker(params, reference=Reference([0, 1.0], np.zeros((2, 2))),
                           feedforward=FeedForward([0, 1.0], np.zeros((1, 3))))
    with pytest.raises(ValueError, match='period'):
        PlantSimulator(P2_X0, params, CascadedPidTracker(params, TrackerGains(rate_hz=30.0)))


def test_feedforward_slot_lookup():
    ff = FeedForward([0.0, 0.5, 1.0], [[1, 2, 3], [4, 5, 6]])
    assert ff.u_at(0.0) == [1, 2, 3] and ff.u_at(0.4999) == [1, 2, 3]
    assert ff.u_at(0.5) == [4, 5, 6] and ff.u_at(7.0) == [4, 5, 6] and ff.u_at(-1) == [1, 2, 3]
