"""The attitude command filter of the plant's controller (controller.CommandFilter) and why it is
there: a 3-DoF plan steps its attitude at every slot boundary, and behind a 50 ms motor lag the
unfiltered attitude loop is driven into a tumble."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from uav_dynamics_sim.controller import CommandFilter, TrackerGains
from uav_dynamics_sim.disturbances import Disturbances
from uav_dynamics_sim.integrate import rollout
from uav_dynamics_sim.models import ThreeDofModel
from uav_dynamics_sim.plant import simulate_tracking
from uav_dynamics_sim.reference import Reference
from isac_common.vehicle import VehicleParams


def test_filter_is_the_exact_discretisation_of_its_ode():
    """Against solve_ivp of theta'' = w^2 (u - theta) - 2 w theta' with u held per period; the
    acceleration it reports is the ODE's right-hand side at the period start."""
    w, h = 7.0, 0.01
    rng = np.random.default_rng(3)
    cmds = np.repeat(rng.uniform(-0.8, 0.8, 12), 10)
    f = CommandFilter(w)
    y = np.array([cmds[0], 0.0])
    for u in cmds:
        th, rt, acc = f.update(float(u), h)
        np.testing.assert_allclose([th, rt], y, atol=1e-10)
        assert acc == pytest.approx(w * w * (u - y[0]) - 2 * w * y[1], abs=1e-8)
        sol = solve_ivp(lambda _t, s: [s[1], w * w * (u - s[0]) - 2 * w * s[1]], (0.0, h), y,
                        method='DOP853', rtol=1e-12, atol=1e-12)
        y = sol.y[:, -1]
    np.testing.assert_allclose([f.theta, f.rate], y, atol=1e-10)
    # a held command is reached without overshoot (critically damped)
    g = CommandFilter(w)
    out = np.array([g.update(1.0 if k else 0.0, h)[0] for k in range(400)])
    assert out.max() <= 1.0 + 1e-12 and out[-1] == pytest.approx(1.0, abs=1e-6)


def _stepping_3dof_reference(params):
    """A 3-DoF plan's reference: attack angle switching between 0 and chi_max with a new heading
    every 0.5 s slot (as the P1 plans at -25 dBm do), integrated by the planner's model."""
    rng = np.random.default_rng(5)
    P = 24
    U = np.column_stack([np.where(np.arange(P) % 2 == 0, params.chi_max, 0.0), rng.uniform(-np.pi, np.pi, P)])
    model = ThreeDofModel(params)
    ro = rollout(model, np.array([0.0, 0.0, 10.0, 0.0]), U, 0.5, 50)
    u_step = U[np.minimum(np.arange(len(ro.t)), P * 50 - 1) // 50]      # the slot's control at each grid point
    acc = model.f(ro.x, u_step)[:, 2:4]
    return Reference(ro.t, ro.x[:, :2], ro.x[:, 2:4], acc)


@pytest.mark.parametrize('lag_s', [0.0, 0.05])
def test_a_stepping_3dof_plan_is_flown_behind_a_motor_lag(lag_s):
    """With the default gains the plant flies the stepping plan to within a metre, with and without
    a 50 ms motor lag, and never saturates a rotor (unfiltered, the steps saturate them: measured
    0.79 s calm).  A stiffer attitude loop (15 rad/s, the old default) behind the lag flies it with
    the filter and tumbles without it (measured 0.66 m vs 143 m: the failure of docs/STUDIES.md)."""
    params = VehicleParams()
    ref = _stepping_3dof_reference(params)
    x0 = np.array([0.0, 0.0, 10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])

    def fly(gains):
        return simulate_tracking(x0, 12.0, ref, params=params, disturbances=Disturbances(motor_tau_s=lag_s),
                                 gains=gains, yaw_hold=0.0)
    log = fly(TrackerGains())
    assert np.all(np.isfinite(log.x))
    assert log.position_error.max() < 1.0, log.position_error.max()
    assert log.saturation_time_s == 0.0
    if lag_s == 0.0:
        assert fly(TrackerGains(attitude_filter_rad_s=0.0)).saturation_time_s > 0.1
    else:
        stiff = dict(kp_att=225.0, kd_att=30.0)
        assert fly(TrackerGains(**stiff)).position_error.max() < 1.0
        off = fly(TrackerGains(attitude_filter_rad_s=0.0, **stiff))
        err = off.position_error[np.isfinite(off.position_error)]
        assert not np.all(np.isfinite(off.x)) or err.max() > 10.0, err.max()
