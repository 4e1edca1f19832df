import numpy as np
import pytest

from uav_dynamics_sim import _equations as eq
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel
from uav_dynamics_sim.vehicle_models import VehicleModelError, make_model
from isac_common.vehicle import VehicleParams

from uds_test_helpers import random_6dof_states


def fd_jacobians(f, x, u, rel=1e-6, u_scale=1.0):
    """Central finite differences of f(x, u) w.r.t. x and u (steps scaled to each variable)."""
    fx = f(x, u)
    A = np.empty((fx.size, x.size))
    B = np.empty((fx.size, u.size))
    for j in range(x.size):
        h = rel * max(1.0, abs(x[j]))
        e = np.zeros_like(x)
        e[j] = h
        A[:, j] = (f(x + e, u) - f(x - e, u)) / (2 * h)
    for j in range(u.size):
        h = rel * max(u_scale, abs(u[j]))
        e = np.zeros_like(u)
        e[j] = h
        B[:, j] = (f(x, u + e) - f(x, u - e)) / (2 * h)
    return A, B


def assert_rel_close(J, Jfd, tol=1e-6, what=''):
    # entry-wise relative error, floored at 1e-3 of the row's largest entry (FD noise on ~0 entries)
    floor = 1e-3 * np.max(np.abs(Jfd), axis=1, keepdims=True) + 1e-12
    rel = np.abs(J - Jfd) / np.maximum(np.abs(Jfd), floor)
    assert rel.max() < tol, f'{what}: max relative error {rel.max():.3e} at {np.unravel_index(rel.argmax(), rel.shape)}'


def test_level_hover_is_equilibrium(params):
    m = SixDofModel(params)
    for yaw in (0.0, 1.0, -2.5):
        x = np.array([450.0, 525.0, 0, 0, 0, 0, yaw, 0, 0, 0])
        np.testing.assert_array_equal(m.f(x, np.zeros(3)), np.zeros(10))
        # rotors equal at hover: Lambda = 0 and sum xi^2 = m g / K_p (20)
        s = m.rotor_speeds_squared(x, np.zeros(3))
        np.testing.assert_allclose(s, params.mass * params.g / params.k_p / 4, rtol=1e-15)
    # any nonzero control or tilt leaves the equilibrium
    x = np.array([0.0, 0, 0, 0, 0, 0, 0, 0, 0, 0])
    assert np.abs(m.f(x, [100.0, 0, 0])[7]) > 0
    assert np.abs(m.f(x, [0, 0, 100.0])[9]) > 0
    assert np.abs(m.f(x + np.eye(10)[5] * 0.1, np.zeros(3))[2]) > 0


def test_translational_rows_follow_lift_vector_15_with_total_lift_20(params):
    """sec(eta) form: independent evaluation of f_L (15) / m with sum L_i from (20), minus drag."""
    m = SixDofModel(params)
    rng = np.random.default_rng(3)
    x, u = random_6dof_states(rng, 50)
    z, e, g_ = x[:, 4], x[:, 5], x[:, 6]
    lift = params.mass * params.g / (np.cos(z) * np.cos(e))
    fx = (np.cos(z) * np.cos(g_) * np.sin(e) + np.sin(z) * np.sin(g_)) * lift
    fy = (np.cos(z) * np.sin(e) * np.sin(g_) - np.sin(z) * np.cos(g_)) * lift
    ax = fx / params.mass - params.k_dx * np.sign(x[:, 2]) * x[:, 2] ** 2 / params.mass
    ay = fy / params.mass - params.k_dy * np.sign(x[:, 3]) * x[:, 3] ** 2 / params.mass
    xd = m.f(x, u)
    np.testing.assert_allclose(xd[:, 2], ax, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(xd[:, 3], ay, rtol=1e-12, atol=1e-12)
    # kinematic rows
    np.testing.assert_array_equal(xd[:, [0, 1, 4, 5, 6]], x[:, [2, 3, 7, 8, 9]])


def test_rotational_rows_match_36(params):
    m = SixDofModel(params)
    rng = np.random.default_rng(4)
    x, u = random_6dof_states(rng, 20)
    s = m.rotor_speeds_squared(x, u)
    lam = -np.sqrt(s[:, 0]) + np.sqrt(s[:, 1]) - np.sqrt(s[:, 2]) + np.sqrt(s[:, 3])
    p_, q_, r_ = x[:, 7], x[:, 8], x[:, 9]
    P = params
    r8 = (P.l * P.k_p * u[:, 0] + (P.i_yy - P.i_zz) * q_ * r_ + P.i_m * lam * q_ - np.sign(p_) * P.k_dmx * p_ ** 2) / P.i_xx
    r9 = (P.l * P.k_p * u[:, 1] + (P.i_zz - P.i_xx) * p_ * r_ - P.i_m * lam * p_ - np.sign(q_) * P.k_dmy * q_ ** 2) / P.i_yy
    r10 = (P.k_m * u[:, 2] + (P.i_xx - P.i_yy) * p_ * q_ - np.sign(r_) * P.k_dmz * r_ ** 2) / P.i_zz
    xd = m.f(x, u)
    np.testing.assert_allclose(xd[:, 7:10], np.column_stack([r8, r9, r10]), rtol=1e-12, atol=1e-12)


def test_rotor_speeds_solve_34_and_20(params):
    m = SixDofModel(params)
    rng = np.random.default_rng(5)
    x, u = random_6dof_states(rng, 30)
    s = m.rotor_speeds_squared(x, u)
    np.testing.assert_allclose(s[:, 1] - s[:, 3], u[:, 0], atol=1e-9)
    np.testing.assert_allclose(s[:, 2] - s[:, 0], u[:, 1], atol=1e-9)
    np.testing.assert_allclose(s[:, 0] + s[:, 2] - s[:, 1] - s[:, 3], u[:, 2], atol=1e-9)
    total = params.mass * params.g / (params.k_p * np.cos(x[:, 4]) * np.cos(x[:, 5]))
    np.testing.assert_allclose(s.sum(axis=1), total, rtol=1e-13)


def test_control_feasibility(params):
    m = SixDofModel(params)
    x = np.zeros(10)
    ok = m.control_feasibility(x, [1e5, -1e5, 2e5])
    assert ok.all_feasible and ok.bound_ratio == pytest.approx(1.0)
    over = m.control_feasibility(x, [1.2e5, 0, 0])
    assert not over.all_feasible and over.over_bound.tolist() == [True, False, False]
    # With a large bound the rotor 4 goes negative: xi4^2 = (S - u3 - 2 u1)/4 < 0.
    big = SixDofModel(VehicleParams(u_max=(1e7, 1e7, 1e7)))
    r = big.control_feasibility(x, [4e5, 0, 0])
    assert not r.all_feasible and r.negative_rotor.tolist() == [False, False, False, True]
    assert not r.over_bound.any()
    # ... and the model stays finite (sqrt floor) with a zero-derivative clamped branch
    assert np.all(np.isfinite(big.f(np.r_[np.zeros(8), 1.0, 0], [4e5, 0, 0])))
    batch = m.control_feasibility(np.zeros((4, 5, 10)), np.zeros((5, 3)))
    assert batch.feasible.shape == (4, 5) and batch.rotor_speeds_squared.shape == (4, 5, 4)


def test_3dof_and_6dof_agree_on_translation(params):
    """Zero roll, pitch = attack angle chi, yaw = heading delta, K_d = K_dx = K_dy (Table II)."""
    m3, m6 = ThreeDofModel(params), SixDofModel(params)
    rng = np.random.default_rng(6)
    n = 40
    v = rng.uniform(-30, 30, (n, 2))
    chi = rng.uniform(0, params.chi_max, n)
    delta = rng.uniform(-np.pi, np.pi, n)
    x3 = np.column_stack([rng.uniform(0, 900, (n, 2)), v])
    x6 = np.column_stack([x3, np.zeros(n), chi, delta, rng.uniform(-1, 1, (n, 3))])
    a3 = m3.f(x3, np.column_stack([chi, delta]))
    a6 = m6.f(x6, rng.uniform(-1e4, 1e4, (n, 3)))
    np.testing.assert_allclose(a6[:, 2:4], a3[:, 2:4], rtol=1e-12, atol=1e-12)


def test_vectorised_shapes_and_broadcast(params):
    m = SixDofModel(params)
    rng = np.random.default_rng(7)
    x, u = random_6dof_states(rng, 12)
    X, U = x.reshape(3, 4, 10), u.reshape(3, 4, 3)
    f = m.f(X, U)
    A, B = m.jacobians(X, U)
    assert f.shape == (3, 4, 10) and A.shape == (3, 4, 10, 10) and B.shape == (3, 4, 10, 3)
    for i in range(3):
        for j in range(4):
            np.testing.assert_array_equal(f[i, j], m.f(X[i, j], U[i, j]))
            Aij, Bij = m.jacobians(X[i, j], U[i, j])
            np.testing.assert_array_equal(A[i, j], Aij)
            np.testing.assert_array_equal(B[i, j], Bij)
    assert m.f(X, u[0]).shape == (3, 4, 10)   # control broadcast
    with pytest.raises(ValueError, match='trailing'):
        m.f(np.zeros(9), np.zeros(3))
    assert make_model('3dof').name == '3dof' and make_model('6dof').nx == 10
    with pytest.raises(VehicleModelError, match=r"^unknown vehicle model '7dof' \(known: 3dof, 6dof\)$"):
        make_model('7dof')


def test_control_bounds(params):
    m3, m6 = ThreeDofModel(params), SixDofModel(params)
    np.testing.assert_array_equal(m6.control_upper, [1e5, 1e5, 2e5])
    np.testing.assert_array_equal(m6.control_lower, [-1e5, -1e5, -2e5])
    assert m3.control_lower[0] == 0.0 and m3.control_upper[0] == params.chi_max
    assert m3.control_lower.shape == (2,) and m3.nu == 2 and m3.nx == 4


@pytest.mark.parametrize('seed', range(6))
def test_6dof_jacobians_match_finite_differences(params, seed):
    m = SixDofModel(params)
    rng = np.random.default_rng(100 + seed)
    x, u = random_6dof_states(rng, 1)
    x, u = x[0], u[0]
    A, B = m.jacobians(x, u)
    Afd, Bfd = fd_jacobians(m.f, x, u, u_scale=1e5)
    assert_rel_close(A, Afd, what='A')
    assert_rel_close(B, Bfd, what='B')


@pytest.mark.parametrize('seed', range(4))
def test_lambda_derivative_through_sqrt_and_lift(params, seed):
    """The gyroscopic Lambda is tiny in f; check its chain rule on its own."""
    rng = np.random.default_rng(200 + seed)
    x, u = random_6dof_states(rng, 1)
    z, e = x[0, 4], x[0, 5]
    u = u[0]
    p = eq.param_vector(params)
    lam, dz, de, d1, d2, d3 = eq.eq6_lambda_partials(z, e, u[0], u[1], u[2], p)
    assert lam == pytest.approx(eq.eq6_lambda(z, e, u[0], u[1], u[2], p), rel=1e-14)
    L = lambda v: eq.eq6_lambda(v[0], v[1], v[2], v[3], v[4], p)
    v0 = np.array([z, e, *u])
    for j, d in enumerate((dz, de, d1, d2, d3)):
        h = 1e-6 * max(1.0, abs(v0[j]))
        ej = np.zeros(5)
        ej[j] = h
        fd = (L(v0 + ej) - L(v0 - ej)) / (2 * h)
        assert d == pytest.approx(fd, rel=1e-6, abs=1e-12)
        assert abs(fd) > 1e-9   # the derivative is really exercised


@pytest.mark.parametrize('seed', range(3))
def test_3dof_jacobians_match_finite_differences(params, seed):
    m = ThreeDofModel(params)
    rng = np.random.default_rng(300 + seed)
    x = np.r_[rng.uniform(0, 900, 2), rng.uniform(-30, 30, 2)]
    u = np.array([rng.uniform(0, params.chi_max), rng.uniform(-np.pi, np.pi)])
    A, B = m.jacobians(x, u)
    Afd, Bfd = fd_jacobians(m.f, x, u)
    assert_rel_close(A, Afd, what='A')
    assert_rel_close(B, Bfd, what='B')


def test_jacobian_on_clamped_rotor_branch():
    big = SixDofModel(VehicleParams(u_max=(1e7, 1e7, 1e7)))
    x = np.r_[0, 0, 3.0, -2.0, 0.1, -0.2, 0.3, 0.5, 1.0, -0.3]
    u = np.array([4e5, 1e4, 2e4])   # xi4^2 < 0 -> clamped
    assert big.rotor_speeds_squared(x, u)[3] < 0
    A, B = big.jacobians(x, u)
    Afd, Bfd = fd_jacobians(big.f, x, u, u_scale=1e5)
    assert_rel_close(A, Afd, what='A')
    assert_rel_close(B, Bfd, what='B')


@pytest.mark.parametrize('model_cls', [SixDofModel, ThreeDofModel])
def test_numba_batch_api_matches_numpy(params, model_cls):
    from uav_dynamics_sim import _kernels
    if not _kernels.AVAILABLE:
        pytest.skip('numba not installed (or ISAC_DISABLE_NUMBA set): no compiled kernel to compare')
    m = model_cls(params)
    rng = np.random.default_rng(8)
    x, u = random_6dof_states(rng, 24)
    if m.name == '3dof':
        x, u = x[:, :4], np.column_stack([rng.uniform(0, 0.7, 24), rng.uniform(-3, 3, 24)])
    X, U = x.reshape(2, 12, -1), u.reshape(2, 12, -1)
    np.testing.assert_allclose(m.f(X, U, backend='numba'), m.f(X, U), rtol=1e-14, atol=1e-12)
    assert len(_kernels.f_batch.signatures) >= 1              # the compiled kernel ran, not a fallback
    A1, B1 = m.jacobians(X, U, backend='numba')
    A0, B0 = m.jacobians(X, U)
    np.testing.assert_allclose(A1, A0, rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(B1, B0, rtol=1e-14, atol=1e-20)


@pytest.mark.parametrize('model_cls', [ThreeDofModel, SixDofModel])
def test_external_acceleration_adds_to_the_translational_rows_only(params, model_cls):
    """with_external_accel(a): h(x, u) + (0, 0, a_x, a_y, 0 ...) in both back-ends, the Jacobians
    unchanged (a constant term); a zero one is bit-identical to the model itself."""
    m = model_cls(params)
    rng = np.random.default_rng(7)
    if m.nx == 10:
        x, u = random_6dof_states(rng, 50)
    else:
        x = np.column_stack([rng.uniform(0, 900, (50, 2)), rng.uniform(-25, 25, (50, 2))])
        u = np.column_stack([rng.uniform(0, params.chi_max, 50), rng.uniform(-4, 4, 50)])
    a = np.array([4.7, -3.3])
    mw = m.with_external_accel(a)
    assert type(mw) is type(m) and np.array_equal(mw.external_accel, a) and not m.external_accel.any()
    expected = m.f(x, u)
    expected[:, 2:4] += a
    for backend in ('numpy', 'numba'):
        np.testing.assert_allclose(mw.f(x, u, backend=backend), expected, rtol=1e-13, atol=1e-12)
        np.testing.assert_array_equal(m.with_external_accel([0.0, 0.0]).f(x, u, backend=backend),
                                      m.f(x, u, backend=backend))
        A, B = m.jacobians(x, u, backend=backend)
        Aw, Bw = mw.jacobians(x, u, backend=backend)
        np.testing.assert_array_equal(A, Aw)
        np.testing.assert_array_equal(B, Bw)
    with pytest.raises(ValueError):
        m.with_external_accel([1.0, np.nan])


def test_trim_inversion_with_the_external_acceleration_inverts_its_rows(params):
    """eq6_trim_attitude with a_ext in the parameter vector gives the attitude whose rows of (36),
    with the same a_ext, produce the asked acceleration (no tilt limit)."""
    rng = np.random.default_rng(3)
    a_ext = np.array([-2.0, 1.5])
    p = eq.param_vector(params, a_ext)
    ax, ay = rng.uniform(-4, 4, 40), rng.uniform(-4, 4, 40)
    vx, vy, yaw = rng.uniform(-20, 20, 40), rng.uniform(-20, 20, 40), rng.uniform(-3, 3, 40)
    roll, pitch, lim = eq.eq6_trim_attitude(ax, ay, vx, vy, yaw, np.inf, p)
    assert not np.any(lim)
    z = np.zeros(40)
    gx, gy, *_ = eq.eq6_accel(vx, vy, roll, pitch, yaw, z, z, z, z, z, z, p)
    np.testing.assert_allclose(gx, ax, atol=1e-10)
    np.testing.assert_allclose(gy, ay, atol=1e-10)
