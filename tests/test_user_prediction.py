"""The users' constant-velocity Kalman filter (isac_common.user_prediction) on known tracks:
reports at 2 Hz with 2 m noise per axis and 0.3 s latency, predicted at a slot midpoint 0.25 s
after receipt (paper slots are 0.5 s). The truth is the test's own closed form."""
from __future__ import annotations

import numpy as np
import pytest

from isac_common.user_prediction import UserPredictor

PERIOD, LATENCY, AHEAD, SIGMA = 0.5, 0.3, 0.25, 2.0
NOISE_RMS = SIGMA * np.sqrt(2.0)       # radial RMS of one report's error


def fly(truth, n_reports: int, seed: int, first_scored: int = 10):
    """Feed reports of ``truth(t)`` (measured at t_k, received at t_k + LATENCY); return the radial
    errors of the prediction and of the newest raw report at receipt + AHEAD, from report
    ``first_scored`` on, with the scoring times."""
    rng = np.random.default_rng(seed)
    up = UserPredictor(1)
    err, raw, times = [], [], []
    for k in range(n_reports):
        t_meas = PERIOD * k
        z = truth(t_meas) + rng.normal(0.0, SIGMA, 2)
        assert up.update(0, True, t_meas, z, SIGMA ** 2 * np.eye(2))
        t_slot = t_meas + LATENCY + AHEAD
        if k >= first_scored:
            pos, cov, present, tracked = up.predict(t_slot)
            assert present[0] and tracked[0] and np.all(np.linalg.eigvalsh(cov[0]) > 0)
            err.append(np.linalg.norm(pos[0] - truth(t_slot)))
            raw.append(np.linalg.norm(z - truth(t_slot)))
            times.append(t_slot)
    return np.array(err), np.array(raw), np.array(times)


@pytest.mark.parametrize('speed', [1.5, 15.0], ids=['walk', 'drive'])
def test_constant_velocity_user_is_predicted_well_under_the_report_noise(speed):
    v = speed * np.array([np.cos(0.7), np.sin(0.7)])
    truth = lambda t: np.array([500.0, 450.0]) + v * t  # noqa: E731
    errs, raws = [], []
    for seed in range(20):
        e, r, _ = fly(truth, 30, seed)
        errs.append(e)
        raws.append(r)
    rms, raw_rms = np.sqrt(np.mean(np.square(errs))), np.sqrt(np.mean(np.square(raws)))
    # measured 1.75 m (walk and drive) against 2.83 m of one report's noise; the newest report
    # taken as is is 2.9 m (walk) / 8.8 m (drive: 15 m/s x 0.55 s of latency and lead) off
    assert rms < 0.7 * NOISE_RMS, rms
    assert rms < 0.7 * raw_rms and (speed < 10 or rms < 0.3 * raw_rms), (rms, raw_rms)


def test_the_prediction_follows_a_heading_change():
    v1, v2, turn = np.array([1.5, 0.0]), np.array([0.0, 1.5]), 10.0

    def truth(t):
        return np.array([500.0, 450.0]) + (v1 * t if t < turn else v1 * turn + v2 * (t - turn))
    late = []
    for seed in range(20):
        e, _r, t = fly(truth, 40, seed)
        late.append(e[t >= turn + 4.0])     # 4 s (8 reports) after the turn
    rms = np.sqrt(np.mean(np.square(late)))
    # the old heading held for those 4.55 s would be 1.5 * 4.55 * sqrt(2) = 9.7 m off
    assert rms < 0.8 * NOISE_RMS, rms


def test_report_covariance_sets_the_gain_and_presence_and_order_are_honoured():
    up = UserPredictor(2)
    assert not up.has_reports
    fallback = np.array([[1.0, 2.0], [3.0, 4.0]])
    pos, present = up.positions_at(0.0, fallback)
    assert np.array_equal(pos, fallback) and present.all()
    up.update(0, True, 0.0, [0.0, 0.0], np.eye(2))
    for k in range(1, 6):
        up.update(0, True, float(k), [0.0, 0.0], np.eye(2))    # at rest at the origin
    p_before = up.predict(6.0)[0][0]
    trusted, doubtful = UserPredictor(1), UserPredictor(1)
    for f in (trusted, doubtful):
        for k in range(6):
            f.update(0, True, float(k), [0.0, 0.0], np.eye(2))
    trusted.update(0, True, 6.0, [10.0, 0.0], 0.01 * np.eye(2))
    doubtful.update(0, True, 6.0, [10.0, 0.0], 1e4 * np.eye(2))
    assert trusted.predict(6.0)[0][0][0] > 9.0            # a precise report moves the estimate there
    assert abs(doubtful.predict(6.0)[0][0][0] - p_before[0]) < 0.1   # a vague one hardly at all
    # user 1 never reported: the fallback; user 0 tracked
    pos, present = up.positions_at(6.0, fallback)
    assert np.array_equal(pos[1], fallback[1]) and np.linalg.norm(pos[0]) < 0.5
    # out of order: ignored and counted
    assert not up.update(0, True, 2.0, [50.0, 50.0], np.eye(2)) and up.out_of_order == 1
    # leaves: absent, track forgotten; rejoins: a new track at its report
    up.update(0, False, 7.0)
    pos, _cov, present, tracked = up.predict(7.5)
    assert not present[0] and not tracked[0]
    up.update(0, True, 8.0, [100.0, -5.0], np.eye(2))
    pos, _cov, present, tracked = up.predict(8.0)
    assert present[0] and tracked[0] and np.allclose(pos[0], [100.0, -5.0])
    with pytest.raises(ValueError):
        UserPredictor(2, accel_psd=float('nan'))
