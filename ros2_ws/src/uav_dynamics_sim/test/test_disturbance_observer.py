"""The disturbance observer against the plant's own simulation: the ground truth is the force the
plant is configured with (Disturbances.wind_force_n, which the plant adds to (36)), never the
observer's code path."""
import numpy as np
import pytest

from isac_common.vehicle import VehicleParams
from uav_dynamics_sim.controller import CascadedPidTracker, TrackerGains
from uav_dynamics_sim.disturbance_observer import DEFAULTS, DisturbanceObserver, ObserverSettings
from uav_dynamics_sim.disturbances import Disturbances
from uav_dynamics_sim.plant import PlantSimulator
from uav_dynamics_sim.reference import Reference

STORM_WIND_N = (14.0, -10.0)        # the storm profile's constant force (disturbances.yaml)


def _fly(dist, duration=3.0, noisy=False):
    """The plant tracking a 10 m/s line (the tracker leans into the wind: the attitude varies);
    (t, states as measured, applied controls) at the 100 Hz control times."""
    vp = VehicleParams()
    ref = Reference(np.array([0.0, duration]), np.array([[0.0, 0.0], [10.0 * duration, 0.0]]))
    tracker = CascadedPidTracker(vp, TrackerGains(), ref, None)
    sim = PlantSimulator(tracker.reference_state(0.0, yaw=0.0), vp, tracker, dist)
    t, xs, us = [sim.t], [sim.measure() if noisy else sim.x.copy()], [np.zeros(3)]
    for _ in range(int(round(duration / sim.period))):
        sim.step()
        t.append(sim.t)
        xs.append(sim.measure() if noisy else sim.x.copy())
        us.append(sim.last_applied.copy())
    return vp, np.array(t), np.array(xs), np.array(us)


def _run(vp, t, xs, us, settings=DEFAULTS):
    obs = DisturbanceObserver(vp, settings)
    out = []
    for k in range(len(t)):
        obs.update(t[k], xs[k], us[k])
        out.append(obs.estimate())
    return out


def test_constant_wind_converges_and_its_covariance_shrinks():
    """Storm's constant force: within 0.05 N after 1.5 s (the model is exact; the tolerance is the
    filter's settling), the claimed std shrinks from the prior's 30 N to below 2.5 N and the
    error stays within 3 claimed sigma once settled."""
    vp, t, xs, us = _fly(Disturbances(wind_force_n=STORM_WIND_N))
    est = _run(vp, t, xs, us)
    wind = np.array(STORM_WIND_N)
    assert est[0].std_n.max() == pytest.approx(DEFAULTS.initial_force_std_n)
    settled = [e for e in est if e.t >= 1.5]
    err = np.array([np.abs(e.force_n - wind).max() for e in settled])
    assert err.max() < 0.05, err.max()
    tr = np.array([e.covariance_n2.trace() for e in est])
    assert est[-1].std_n.max() < 2.5 and tr[-1] < 0.01 * tr[0] and np.diff(tr).max() <= 1e-6 * tr[0]
    np.testing.assert_allclose(est[-1].accel_mps2, wind / vp.mass, atol=0.05 / vp.mass)
    # the estimate is the wind, not a constant the tracker's lean could also explain: the vehicle's
    # own acceleration (lift at the leaning attitude, drag at 10 m/s) is far from zero here
    assert np.abs(xs[150:, 4:6]).max() > 0.2


def test_zero_wind_stays_near_zero():
    vp, t, xs, us = _fly(Disturbances())
    est = _run(vp, t, xs, us)
    assert max(np.abs(e.force_n).max() for e in est) < 0.02


def test_noisy_odometry_estimate_within_its_claimed_uncertainty():
    """The gale's odometry noise (0.5 m, 0.25 m/s white) on the measured states, constant storm
    force: after 2 s the error is within 3 claimed sigma per axis at >= 95 % of the samples and its
    RMS below 2 N."""
    vp, t, xs, us = _fly(Disturbances(wind_force_n=STORM_WIND_N, odom_pos_std_m=0.5, odom_vel_std_mps=0.25,
                                      seed=3), duration=5.0, noisy=True)
    est = [e for e in _run(vp, t, xs, us) if e.t >= 2.0]
    err = np.array([e.force_n for e in est]) - np.array(STORM_WIND_N)
    sig = np.array([e.std_n for e in est])
    assert np.mean(np.all(np.abs(err) <= 3 * sig, axis=1)) >= 0.95
    assert np.sqrt(np.mean(np.sum(err ** 2, axis=1))) < 2.0


def test_lost_thrust_of_saturated_rotors_is_not_wind():
    """Calm air, the vehicle held at a tilt (roll 1.0, pitch 0.9 rad) where the lift (20) asks every
    rotor for more than xi_max^2: the plant's horizontal acceleration is that of the clamped lift,
    a third short of (36)'s.  The observer's model is the plant's saturated rows, so the shortfall
    is not wind (the old batch estimate called it ~(32, -19) m/s^2 of wind, docs/STUDIES.md)."""
    from uav_dynamics_sim.models import SixDofModel
    vp = VehicleParams()
    sim = PlantSimulator(np.array([0.0, 0.0, 5.0, 0.0, 1.0, 0.9, 0.0, 0.0, 0.0, 0.0]), vp, None)
    obs = DisturbanceObserver(vp)
    obs.update(sim.t, sim.x, np.zeros(3))
    x0 = sim.x.copy()
    for _ in range(30):
        sim.step(u_override=(0.0, 0.0, 0.0))
        obs.update(sim.t, sim.x, np.zeros(3))
    assert sim.saturation_time_s == pytest.approx(0.3)
    dv = (sim.x[2:4] - x0[2:4]) / 0.3                       # the plant's mean acceleration
    unsat = SixDofModel(vp).f(x0, np.zeros(3))[2:4]         # (36) without the clamp
    assert np.linalg.norm(dv - unsat) * vp.mass > 20.0       # a shortfall worth > 20 N of "wind"
    assert np.abs(obs.estimate().force_n).max() < 0.2


def test_bad_input_refused_and_stale_samples_ignored():
    obs = DisturbanceObserver()
    with pytest.raises(ValueError, match='10 values'):
        obs.update(0.0, np.zeros(4))
    with pytest.raises(ValueError, match='finite'):
        obs.update(0.0, np.full(10, np.nan))
    obs.update(1.0, np.zeros(10))
    obs.update(0.5, np.ones(10))                      # older: ignored
    assert obs.estimate().t == 1.0 and obs.estimate().samples == 1
    with pytest.raises(ValueError, match='velocity_std_mps'):
        ObserverSettings(velocity_std_mps=0.0)
