import numpy as np
import pytest

from uav_dynamics_sim import integrate as I
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel

from uds_test_helpers import P2_X0, smooth_controls

needs_numba = pytest.mark.skipif(not I.NUMBA_AVAILABLE, reason='numba not installed (or ISAC_DISABLE_NUMBA set): '
                                 'only the numpy reference exists to compare')


def test_rollout_shapes_and_time_grid(params):
    m = SixDofModel(params)
    U = np.zeros((6, 3))
    r = I.rollout(m, P2_X0, U, 0.5, 50)
    assert r.t.shape == (301,) and r.x.shape == (301, 10) and r.slot_of_step.shape == (300,)
    np.testing.assert_array_equal(r.slot_times, np.arange(7) * 0.5)   # exact slot boundaries
    np.testing.assert_array_equal(r.slot_of_step[::50], np.arange(6))
    np.testing.assert_array_equal(r.x[0], P2_X0)
    assert r.dt == 0.01
    rs = I.rollout_with_sensitivities(m, P2_X0, U, 0.5, 50)
    assert rs.A_k.shape == (300, 10, 10) and rs.B_k.shape == (300, 10, 3)
    np.testing.assert_array_equal(rs.x, r.x)
    with pytest.raises(ValueError, match='controls'):
        I.rollout(m, P2_X0, np.zeros((6, 2)), 0.5, 50)
    with pytest.raises(ValueError, match='steps_per_slot'):
        I.rollout(m, P2_X0, U, 0.5, 0)
    with pytest.raises(ValueError, match='x0'):
        I.rollout(m, P2_X0[:4], U, 0.5, 5)


def _step_fd(model, x, u, dt, rel_x=1e-5, rel_u=1e-3, u_scale=1.0):
    """FD Jacobians of the RK4 step map (5-point stencil, O(h^4) truncation, so steps can be large
    enough to stay clear of rounding noise).  Differencing the increment Phi(x, u) - x (derivative
    A - I) keeps the ~500 m positions out of the rounding noise; A is returned."""
    def inc(xx, uu):   # RK4 increment, formed without adding x (no rounding at the scale of x)
        k1 = model.f(xx, uu)
        k2 = model.f(xx + 0.5 * dt * k1, uu)
        k3 = model.f(xx + 0.5 * dt * k2, uu)
        k4 = model.f(xx + dt * k3, uu)
        return (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)

    def d5(fun, h):
        return (-fun(2 * h) + 8 * fun(h) - 8 * fun(-h) + fun(-2 * h)) / (12 * h)

    A = np.empty((model.nx, model.nx))
    B = np.empty((model.nx, model.nu))
    for j in range(model.nx):
        e = np.eye(model.nx)[j]
        A[:, j] = d5(lambda s: inc(x + s * e, u), rel_x * max(1.0, abs(x[j])))
    for j in range(model.nu):
        e = np.eye(model.nu)[j]
        B[:, j] = d5(lambda s: inc(x, u + s * e), rel_u * max(u_scale, abs(u[j])))
    return A + np.eye(model.nx), B


def _rel_err(J, Jfd):
    floor = 1e-3 * np.max(np.abs(Jfd), axis=1, keepdims=True) + 1e-12
    return (np.abs(J - Jfd) / np.maximum(np.abs(Jfd), floor)).max()


@pytest.mark.parametrize('backend', ['numpy', pytest.param('numba', marks=needs_numba)])
def test_discrete_step_jacobians_match_finite_differences(params, backend):
    m = SixDofModel(params)
    rng = np.random.default_rng(11)
    U = smooth_controls(rng, 8, amp=(3e4, 3e4, 1e5))
    r = I.rollout_with_sensitivities(m, P2_X0, U, 0.25, 5, backend=backend)
    # the trajectory visits large angles and rates; check several of its steps
    assert np.abs(r.x[:, 7:10]).max() > 0.5
    for k in (0, 7, 19, 33):
        A, B = _step_fd(m, r.x[k], U[r.slot_of_step[k]], r.dt, u_scale=1e5)
        assert _rel_err(r.A_k[k], A) < 1e-6
        assert _rel_err(r.B_k[k], B) < 1e-6
        # and the step map itself is the RK4 step
        np.testing.assert_allclose(r.x[k + 1], I.rk4_step(m, r.x[k], U[r.slot_of_step[k]], r.dt), rtol=1e-14)


@pytest.mark.parametrize('backend', ['numpy', pytest.param('numba', marks=needs_numba)])
def test_discrete_step_jacobians_3dof(params, backend):
    m = ThreeDofModel(params)
    U = np.array([[0.3, 0.2], [0.7, -1.0], [0.1, 2.5]])
    r = I.rollout_with_sensitivities(m, [450, 525, -12, -27.4955], U, 0.5, 5, backend=backend)
    for k in (0, 6, 14):
        A, B = _step_fd(m, r.x[k], U[r.slot_of_step[k]], r.dt)
        assert _rel_err(r.A_k[k], A) < 1e-6
        assert _rel_err(r.B_k[k], B) < 1e-6


def test_chained_sensitivities_give_the_rollout_gradient(params):
    """Products of A_k and sums of A..B_k over a slot = d x_final / d controls (what the adjoint uses)."""
    m = SixDofModel(params)
    rng = np.random.default_rng(12)
    U = smooth_controls(rng, 4)
    r = I.rollout_with_sensitivities(m, P2_X0, U, 0.5, 10)
    n_steps = r.A_k.shape[0]
    G = np.zeros((10, U.size))
    Phi = np.eye(10)
    for k in range(n_steps - 1, -1, -1):
        j = r.slot_of_step[k]
        G[:, 3 * j:3 * j + 3] += Phi @ r.B_k[k]
        Phi = Phi @ r.A_k[k]
    for j in range(U.size):
        h = 1.0
        Up, Um = U.copy(), U.copy()
        Up.flat[j] += h
        Um.flat[j] -= h
        fd = (I.rollout(m, P2_X0, Up, 0.5, 10).x[-1] - I.rollout(m, P2_X0, Um, 0.5, 10).x[-1]) / (2 * h)
        np.testing.assert_allclose(G[:, j], fd, rtol=1e-5, atol=1e-9 * np.abs(fd).max())


@pytest.mark.parametrize('model_cls', [SixDofModel, ThreeDofModel])
def test_rk4_fourth_order(params, model_cls):
    m = model_cls(params)
    if m.name == '6dof':
        x0, U = P2_X0, smooth_controls(np.random.default_rng(13), 8, amp=(2e4, 2e4, 1e5))
    else:
        x0, U = np.array([450, 525, -12, -27.4955]), np.array([[0.5, 0.3], [0.2, 2.0]] * 4)
    T = 0.5
    ref = I.rollout(m, x0, U, T, 400, backend='numpy').x[-1]
    errs = [np.abs(I.rollout(m, x0, U, T, K, backend='numpy').x[-1] - ref).max() for K in (5, 10)]
    ratio = errs[0] / errs[1]
    assert 13.0 < ratio < 19.0, (errs, ratio)


@needs_numba
@pytest.mark.parametrize('model_cls', [SixDofModel, ThreeDofModel])
def test_numba_matches_numpy(params, model_cls):
    m = model_cls(params)
    rng = np.random.default_rng(14)
    if m.name == '6dof':
        x0, U = P2_X0, smooth_controls(rng, 12)
    else:
        x0 = np.array([450, 525, -12, -27.4955])
        U = np.column_stack([rng.uniform(0, params.chi_max, 12), rng.uniform(-3, 3, 12)])
    a = I.rollout_with_sensitivities(m, x0, U, 0.5, 50, backend='numba')
    b = I.rollout_with_sensitivities(m, x0, U, 0.5, 50, backend='numpy')
    assert a.backend == 'numba' and b.backend == 'numpy'
    from uav_dynamics_sim import _kernels
    assert len(_kernels.rk4_rollout_sens.signatures) >= 1     # the compiled kernel ran, not a fallback
    scale = np.abs(b.x).max(axis=0)
    assert (np.abs(a.x - b.x) / scale).max() < 1e-12
    assert np.abs(a.A_k - b.A_k).max() < 1e-12 * max(1.0, np.abs(b.A_k).max())
    assert np.abs(a.B_k - b.B_k).max() < 1e-12 * np.abs(b.B_k).max()
    c = I.rollout(m, x0, U, 0.5, 50, backend='numba')
    np.testing.assert_array_equal(c.x, a.x)


@pytest.mark.parametrize('backend', ['numpy', pytest.param('numba', marks=needs_numba)])
def test_open_loop_replay_is_bit_for_bit_deterministic(params, backend):
    m = SixDofModel(params)
    U = smooth_controls(np.random.default_rng(15), 8)
    a = I.rollout(m, P2_X0, U, 0.5, 50, backend=backend)
    b = I.rollout(SixDofModel(params), P2_X0.copy(), U.copy(), 0.5, 50, backend=backend)
    assert a.x.tobytes() == b.x.tobytes()
    assert a.t.tobytes() == b.t.tobytes()


def test_generic_model_uses_numpy_backend(params):
    class Integrator1D:
        name, nx, nu = 'double-integrator', 2, 1

        def f(self, x, u):
            x, u = np.asarray(x), np.asarray(u)
            return np.stack([x[..., 1], u[..., 0] + 0 * x[..., 0]], axis=-1)

        def jacobians(self, x, u):
            A = np.zeros(np.shape(x)[:-1] + (2, 2))
            A[..., 0, 1] = 1
            B = np.zeros(np.shape(x)[:-1] + (2, 1))
            B[..., 1, 0] = 1
            return A, B

    r = I.rollout_with_sensitivities(Integrator1D(), [0.0, 0.0], np.array([[1.0], [-1.0]]), 1.0, 4)
    assert r.backend == 'numpy'
    np.testing.assert_allclose(r.x[4], [0.5, 1.0], atol=1e-14)   # exact for polynomials of degree <= 4
    np.testing.assert_allclose(r.A_k[0], [[1, 0.25], [0, 1]], atol=1e-15)
    np.testing.assert_allclose(r.B_k[0, :, 0], [0.25 ** 2 / 2, 0.25], atol=1e-15)
    with pytest.raises(ValueError):
        I.rollout(Integrator1D(), [0.0, 0.0], np.ones((2, 1)), 1.0, 4, backend='numba')


def test_rollout_is_reproducible_across_processes(params):
    """Same numbers bit-for-bit in a fresh interpreter (what exact re-runs of a mission rely on)."""
    import hashlib
    import os
    import subprocess
    import sys

    import uav_dynamics_sim

    code = (
        'import hashlib, numpy as np\n'
        'from uav_dynamics_sim import integrate as I\n'
        'from uav_dynamics_sim.models import SixDofModel\n'
        'U = np.array([[800.0, -500.0, 9000.0], [-800.0, 500.0, -9000.0]] * 4)\n'
        'x0 = np.array([450.0, 525.0, -1.0, -15.0, 0.67638, -0.001, -0.26295, 0.0, 0.0, 0.0])\n'
        'r = I.rollout_with_sensitivities(SixDofModel(), x0, U, 0.5, 50)\n'
        'print(hashlib.sha256(r.x.tobytes() + r.A_k.tobytes() + r.B_k.tobytes()).hexdigest())\n')
    pkg_root = os.path.dirname(os.path.dirname(os.path.abspath(uav_dynamics_sim.__file__)))
    env = dict(os.environ, PYTHONPATH=pkg_root + os.pathsep + os.environ.get('PYTHONPATH', ''))
    out = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    U = np.array([[800.0, -500.0, 9000.0], [-800.0, 500.0, -9000.0]] * 4)
    r = I.rollout_with_sensitivities(SixDofModel(params), P2_X0, U, 0.5, 50)
    assert out.stdout.strip() == hashlib.sha256(r.x.tobytes() + r.A_k.tobytes() + r.B_k.tobytes()).hexdigest()
