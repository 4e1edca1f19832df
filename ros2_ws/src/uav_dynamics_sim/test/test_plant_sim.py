"""The plant simulator (controller + saturated vehicle + disturbances): tracking, saturation,
independence from the planner's grid, against independent references (scipy solve_ivp on the
model equations, a rotor-level right-hand side written here from (17)-(20))."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from uav_dynamics_sim import _kernels
from uav_dynamics_sim.controller import CascadedPidTracker, TrackerGains, trim_attitude
from uav_dynamics_sim.disturbances import Disturbances
from uav_dynamics_sim.integrate import rollout
from uav_dynamics_sim.models import SixDofModel
from uav_dynamics_sim.plant import PlantSimulator, simulate_tracking
from uav_dynamics_sim.reference import FeedForward, Reference, plan_from_profile
from uav_dynamics_sim.trajectories import circle_reference, corner_reference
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
    """Physics forced onto the planner's own 10 ms grid (never the default): the difference-form
    feed-forward then replays the plan bit for bit with zero correction."""
    params, U, ro = open_loop_plan
    ff, plan = plan_from_profile(ro.slot_times, U, P2_X0, params)
    log = simulate_tracking(P2_X0, 10.0, plan, params=params, feedforward=ff,
                            physics_rate_hz=1.0 / params.integration_step_s)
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
    # and against the open-loop truth itself: the controls integrated independently (DOP853)
    truth = _open_loop_dop853(params, U, 0.5, log.t)
    assert np.hypot(*(log.x[:, :2] - truth[:, :2]).T).max() < 0.01


def _open_loop_dop853(params, U, slot_s: float, t: np.ndarray) -> np.ndarray:
    """The 6-DoF model's flight under the slot controls ``U`` from P2_X0 (scipy DOP853, rtol
    1e-10, the model's equations only), sampled at the times ``t`` (within the plan)."""
    model = SixDofModel(params)
    x, out = np.asarray(P2_X0, float), np.empty((len(t), model.nx))
    for n, u in enumerate(U):
        a, b = n * slot_s, (n + 1) * slot_s
        k = (t >= a - 1e-12) & ((t < b - 1e-12) | (n == len(U) - 1))
        sol = solve_ivp(lambda _t, y: model.f(y, u), (a, b), x, method='DOP853', dense_output=True,
                        rtol=1e-10, atol=1e-9)
        assert sol.success
        out[k] = sol.sol(t[k]).T
        x = sol.y[:, -1]
    return out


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


def test_corner_at_20mps_saturates_and_overshoots(params):
    ref = corner_reference(20.0, 100.0, 200.0, params=params)
    log = simulate_tracking(ref.state6(0.0), 15.0, ref, params=params)
    assert np.all(np.isfinite(log.x)) and np.all(np.isfinite(log.u))
    assert log.saturated[:, :2].any() and log.tilt_limited.any()
    assert np.all(np.abs(log.u) <= np.array(params.u_max))
    before = log.t < 100.0 / 20.0
    assert log.position_error[before].max() < 0.01           # straight leg at trim: exact
    overshoot = log.x[:, 0].max() - 100.0                    # beyond the second leg's line x = 100
    # Physics bound: braking from 20 m/s at the largest tilt (lift limit) with the quadratic drag,
    # dv/dt = -(g tan(tilt) + k v^2 / m), stops in d = m / (2 k) ln(1 + k v^2 / (m g tan(tilt))):
    # no controller overshoots less; a sound cascade stays within 2.5 d (it tilts in a few 0.1 s).
    tilt = math.acos(1.0 / (0.9 * params.max_thrust_to_weight))
    k, a = params.k_dx / params.mass, params.g * math.tan(tilt)
    d_min = math.log(1.0 + k * 20.0 ** 2 / a) / (2.0 * k)
    assert d_min < overshoot < 2.5 * d_min, (overshoot, d_min)
    assert np.abs(log.x[-100:, 0] - 100.0).max() < 2.5       # settles back onto the second leg
    # the controller's tilt limit is the rotors' lift limit: cos(tilt) >= 1 / (0.9 * 2)
    assert np.abs(log.x[:, 4:6]).max() <= math.acos(1.0 / (0.9 * params.max_thrust_to_weight)) + 0.05


def test_level_flight_beyond_the_thrust_limit_saturates_the_rotors(params):
    """30 m/s level flight needs a tilt of ~1.28 rad against the Table II drag, i.e. a lift of
    ~3.5 m g: with max_thrust_to_weight 2 the rotors clamp and the vehicle cannot keep up."""
    ref = corner_reference(30.0, 300.0, 10.0, params=params)
    log = simulate_tracking(ref.state6(0.0), 3.0, ref, params=params)
    assert log.saturation_time_s > 2.5
    assert log.position_error[-1] > 1.0
    fast = simulate_tracking(ref.state6(0.0), 3.0, ref, params=VehicleParams(max_thrust_to_weight=4.0),
                             gains=TrackerGains(max_tilt_rad=1.3))
    assert fast.saturation_time_s == 0.0 and fast.position_error.max() < 0.01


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


@pytest.mark.skipif(not _kernels.AVAILABLE, reason='numba not installed: only the numpy plant exists')
def test_numpy_and_numba_plants_agree(params):
    ref = circle_reference(150.0, 20.0, 1.0, params=params)
    a = simulate_tracking(ref.state6(0.0), 1.0, ref, params=params, backend='numpy')
    b = simulate_tracking(ref.state6(0.0), 1.0, ref, params=params, backend='numba')
    assert len(_kernels.rk4_held.signatures) >= 1       # the compiled kernel really ran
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
    with pytest.raises(ValueError, match='physics'):
        PlantSimulator(P2_X0, params, CascadedPidTracker(params, TrackerGains(rate_hz=30.0)))
    with pytest.raises(ValueError, match='physics_rate_hz'):
        PlantSimulator(P2_X0, params, physics_rate_hz=0.0)
    with pytest.raises(ValueError, match='thrust_margin'):
        TrackerGains(thrust_margin=1.5)


def test_feedforward_slot_lookup():
    ff = FeedForward([0.0, 0.5, 1.0], [[1, 2, 3], [4, 5, 6]])
    assert ff.u_at(0.0) == [1, 2, 3] and ff.u_at(0.4999) == [1, 2, 3]
    assert ff.u_at(0.5) == [4, 5, 6] and ff.u_at(7.0) == [4, 5, 6] and ff.u_at(-1) == [1, 2, 3]


# ------------------------------------------------------------------------------------------
# Independent references
# ------------------------------------------------------------------------------------------
def _zoh_solve_ivp(rhs, x0, t, u_of_period):
    """solve_ivp (DOP853, rtol 1e-11) period by period with the plant's applied controls held."""
    xs = [np.asarray(x0, dtype=float)]
    for k in range(len(t) - 1):
        sol = solve_ivp(lambda _t, x: rhs(x, u_of_period[k]), (t[k], t[k + 1]), xs[-1], method='DOP853',
                        rtol=1e-11, atol=1e-11)
        assert sol.success
        xs.append(sol.y[:, -1])
    return np.array(xs)


def _rotor_rhs(params):
    """Right-hand side written from the rotors: xi_i^2 by solving (34) with the lift (20) as a
    4x4 linear system, clamped to [0, xi_max^2]; lift K_p sum xi_i^2 along the thrust direction
    of (15), torques (17) l K_p (xi2^2 - xi4^2), l K_p (xi3^2 - xi1^2), K_m (xi1^2 - xi2^2 + xi3^2 -
    xi4^2), the gyroscopic term (18), Coriolis and friction (19) as in (36)."""
    p = params
    mix = np.array([[0, 1, 0, -1], [-1, 0, 1, 0], [1, -1, 1, -1], [1, 1, 1, 1]], dtype=float)
    hi = p.max_rotor_speed_squared

    def rhs(x, u):
        X, Y, vx, vy, r, q, y, wr, wp, wy = x
        S = p.mass * p.g / (p.k_p * math.cos(r) * math.cos(q))
        s = np.clip(np.linalg.solve(mix, [u[0], u[1], u[2], S]), 0.0, hi)
        lift = p.k_p * s.sum()
        dx = math.cos(r) * math.sin(q) * math.cos(y) + math.sin(r) * math.sin(y)
        dy = math.cos(r) * math.sin(q) * math.sin(y) - math.sin(r) * math.cos(y)
        xi = np.sqrt(np.maximum(s, 1e-9))
        lam = -xi[0] + xi[1] - xi[2] + xi[3]
        ax = lift * dx / p.mass - p.k_dx * abs(vx) * vx / p.mass
        ay = lift * dy / p.mass - p.k_dy * abs(vy) * vy / p.mass
        t1 = p.arm_length * p.k_p * (s[1] - s[3])
        t2 = p.arm_length * p.k_p * (s[2] - s[0])
        t3 = p.k_m * (s[0] - s[1] + s[2] - s[3])
        dwr = (t1 + (p.i_yy - p.i_zz) * wp * wy + p.i_m * lam * wp - p.k_dmx * abs(wr) * wr) / p.i_xx
        dwp = (t2 + (p.i_zz - p.i_xx) * wr * wy - p.i_m * lam * wr - p.k_dmy * abs(wp) * wp) / p.i_yy
        dwy = (t3 + (p.i_xx - p.i_yy) * wr * wp - p.k_dmz * abs(wy) * wy) / p.i_zz
        return np.array([vx, vy, ax, ay, wr, wp, wy, dwr, dwp, dwy])
    return rhs


def _aggressive_plan(params, amp=(15000.0, 15000.0, 1e5)):
    U = smooth_controls(np.random.default_rng(21), 8, amp)
    return plan_from_profile(np.arange(9) * 0.5, U, P2_X0, params)


def test_plant_agrees_with_solve_ivp_without_saturation(params, open_loop_plan):
    _, U, ro = open_loop_plan
    ff, plan = plan_from_profile(ro.slot_times, U, P2_X0, params)
    log = simulate_tracking(P2_X0, 2.0, plan, params=params, feedforward=ff, saturate=False)
    model = SixDofModel(params)
    ref = _zoh_solve_ivp(lambda x, u: model.f(x, u), P2_X0, log.t, log.u_applied)
    np.testing.assert_allclose(log.x, ref, rtol=0, atol=1e-8)


def test_saturated_plant_agrees_with_a_rotor_level_solve_ivp(params):
    ff, plan = _aggressive_plan(params)
    log = simulate_tracking(P2_X0, 2.0, plan, params=params, feedforward=ff)
    assert log.saturation_time_s > 0.5                      # the clamp really acts in this window
    rotor = _rotor_rhs(params)
    ref = _zoh_solve_ivp(rotor, P2_X0, log.t, log.u_applied)
    # the plant's equations are the rotor-level physics (adaptive integration of both)
    plant_model = PlantSimulator(P2_X0, params).model
    same = _zoh_solve_ivp(lambda x, u: plant_model.f(x, u), P2_X0, log.t[:101], log.u_applied[:100])
    np.testing.assert_allclose(same, ref[:101], rtol=0, atol=1e-7)
    # RK4 at 1 ms across the clamp's kinks converges at low order: mm over the ~30 m flown ...
    err = np.abs(log.x - ref).max(axis=0)
    assert err[:4].max() < 5e-3 and err[4:].max() < 1e-4
    # ... and shrinks with the physics step
    fine = simulate_tracking(P2_X0, 2.0, plan, params=params, feedforward=ff, physics_rate_hz=10000.0)
    ref_f = _zoh_solve_ivp(rotor, P2_X0, fine.t, fine.u_applied)
    assert np.abs(fine.x - ref_f).max() < 0.3 * err.max()


def test_aggressive_profile_saturates_and_rotor_speeds_stay_in_bounds(params):
    ff, plan = _aggressive_plan(params)
    sim = PlantSimulator(P2_X0, params, CascadedPidTracker(params, reference=plan, feedforward=ff), t0=0.0)
    demanded_out, realised = [], []
    mix = np.array([[0, 1, 0, -1], [-1, 0, 1, 0], [1, -1, 1, -1], [1, 1, 1, 1]], dtype=float)
    hi = params.max_rotor_speed_squared
    for _ in range(400):
        x, u = sim.x.copy(), sim.last_applied
        sim.step()
        u = sim.last_applied                                  # held over the period from x
        S = params.mass * params.g / (params.k_p * math.cos(x[4]) * math.cos(x[5]))
        s = np.linalg.solve(mix, [u[0], u[1], u[2], S])       # what the controller demanded
        demanded_out.append(bool(np.any((s < 0) | (s > hi))))
        v, ratio, _ = sim.model.saturation(x, u)              # what the plant's rotors realise
        realised.append(np.linalg.solve(mix, [v[0], v[1], v[2], ratio * S]))
    log = sim.log()
    realised = np.array(realised)
    assert realised.min() >= -1e-6 * hi and realised.max() <= hi * (1 + 1e-9)   # motors cannot pull
    assert realised.max() == pytest.approx(hi) and realised.min() == pytest.approx(0.0, abs=1e-6 * hi)
    assert log.saturation_time_s > 0.5
    assert sum(log.rotor_saturation_time_s) >= log.saturation_time_s
    # time in saturation (counted at 1 ms) against the independent check at the 10 ms control times
    assert log.saturation_time_s == pytest.approx(0.01 * sum(demanded_out), abs=0.1 + 0.1 * log.saturation_time_s)
    assert np.all(np.isfinite(log.x))


def test_physics_rate_is_not_the_planners_grid(params, open_loop_plan):
    """An aggressive profile flown with 1 kHz physics and with the planner's 10 ms step differ
    measurably (the plant is not a replay of the plan); a gentle one agrees closely."""
    ff, plan = _aggressive_plan(params)
    a = simulate_tracking(P2_X0, 4.0, plan, params=params, feedforward=ff)
    b = simulate_tracking(P2_X0, 4.0, plan, params=params, feedforward=ff, physics_rate_hz=100.0)
    assert np.abs(a.x[:, :2] - b.x[:, :2]).max() > 1e-3
    _, U, ro = open_loop_plan
    ff, plan = plan_from_profile(ro.slot_times, U, P2_X0, params)
    a = simulate_tracking(P2_X0, 4.0, plan, params=params, feedforward=ff)
    b = simulate_tracking(P2_X0, 4.0, plan, params=params, feedforward=ff, physics_rate_hz=100.0)
    assert 0.0 < np.abs(a.x[:, :2] - b.x[:, :2]).max() < 1e-6


def test_start_state_of_a_plan_without_attitude_is_trimmed(params):
    """A reference without attitude (P0/P1 plans): the start state has the plan's position and
    velocity and an attitude whose model (36) acceleration is the plan's initial acceleration."""
    full = circle_reference(150.0, 15.0, 5.0, params=params)
    ref = Reference(full.t, full.position, full.velocity, full.acceleration)
    x0 = CascadedPidTracker(params, reference=ref).reference_state(0.0, yaw=0.0)
    np.testing.assert_array_equal(x0[:4], np.r_[full.position[0], full.velocity[0]])
    np.testing.assert_allclose(SixDofModel(params).f(x0, np.zeros(3))[2:4], full.acceleration[0], atol=1e-9)
    assert abs(x0[4]) > 0.1 and x0[6] == 0.0


def test_disturbance_process_steps_itself():
    d = Disturbances(wind_force_n=(3.0, -6.0), gust_std_n=2.0, gust_tau_s=0.5, motor_tau_s=0.05, seed=3)
    proc = d.process(3.0)
    assert proc.time_varying
    np.testing.assert_allclose(proc.xdot_extra[2:4], [1.0, -2.0])
    u = np.array([100.0, -50.0, 10.0])
    for _ in range(50):                        # 50 ms = one lag time constant
        proc.step(1e-3, u)
    np.testing.assert_allclose(proc.applied(u), u * (1 - math.exp(-1.0)), rtol=1e-9)
    gust = []
    for _ in range(20000):
        proc.step(1e-3, u)
        gust.append(proc.gust.copy())
    assert np.std(np.array(gust)) == pytest.approx(2.0, rel=0.25)   # stationary OU std
    assert not Disturbances(wind_force_n=(1.0, 0.0)).process(3.0).time_varying


def test_disturbances_from_the_plant_node_parameters():
    node = {'wind_force_n': [3, -2.0], 'gust_std_n': 1, 'gust_tau_s': 2.5, 'odom_pos_std_m': 0.02,
            'odom_vel_std_mps': 0.0, 'motor_tau_s': 0.01, 'seed': 8}
    d = Disturbances.from_params(node.__getitem__)
    assert d == Disturbances(wind_force_n=(3.0, -2.0), gust_std_n=1.0, gust_tau_s=2.5, odom_pos_std_m=0.02,
                             motor_tau_s=0.01, seed=8)
    assert (d.odom_att_std_rad, d.odom_rate_std_radps) == (0.0, 0.0)    # no node parameters
    with pytest.raises(ValueError, match='gust_tau_s'):
        Disturbances.from_params({**node, 'gust_tau_s': 0.0}.__getitem__)
