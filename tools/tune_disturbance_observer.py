"""Measure the disturbance observer (uav_dynamics_sim.disturbance_observer) against the plant.

The plant simulator (saturated 6-DoF (36) at 1 kHz, cascaded PID at 100 Hz) tracks a straight
line at 10 m/s for ``--duration`` s under a named profile of isac_bringup/config/disturbances.yaml;
the observer takes its states at the control times (``--odometry true``: the noise-free state, as
the plant node publishes /uav/odometry; ``noisy``: with the profile's odometry noise added) and the
applied controls.  Printed per (settings, profile): RMS of the estimate minus the plant's true
force (wind + gust, the plant's own term) after ``--settle`` s; against the true force averaged over
the next ``--ahead`` s (what a replan window that holds the estimate constant flies in); against the
constant wind only; and the mean 1-sigma the observer claims.

    ./isac exec python tools/tune_disturbance_observer.py --seeds 0 1 2 3 4
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import sys
from pathlib import Path

import numpy as np
import yaml

from isac_common.vehicle import VehicleParams
from uav_dynamics_sim.controller import CascadedPidTracker, TrackerGains
from uav_dynamics_sim.disturbance_observer import DEFAULTS, DisturbanceObserver
from uav_dynamics_sim.disturbances import Disturbances
from uav_dynamics_sim.plant import PlantSimulator
from uav_dynamics_sim.reference import Reference

PROFILES = Path(__file__).resolve().parents[1] / 'ros2_ws/src/isac_bringup/config/disturbances.yaml'


def profile(name: str, seed: int) -> Disturbances:
    d = dict(yaml.safe_load(PROFILES.read_text())['profiles'][name])
    d.pop('description', None)
    return Disturbances.from_dict({**d, 'seed': seed})


def flight(dist: Disturbances, duration: float, vp: VehicleParams):
    """(t, measured states, applied controls, true force (N, 2)) of one flight."""
    ref = Reference(np.array([0.0, duration]), np.array([[0.0, 0.0], [10.0 * duration, 0.0]]))
    tracker = CascadedPidTracker(vp, TrackerGains(), ref, None)
    sim = PlantSimulator(tracker.reference_state(0.0, yaw=0.0), vp, tracker, dist)
    t, xs, us, fs = [sim.t], [sim.x.copy()], [np.zeros(3)], [sim.proc.xdot_extra[2:4] * vp.mass]
    for _ in range(int(round(duration / sim.period))):
        sim.step()
        t.append(sim.t)
        xs.append(sim.x.copy())
        us.append(sim.last_applied.copy())
        fs.append(sim.proc.xdot_extra[2:4] * vp.mass)
    return np.array(t), np.array(xs), np.array(us), np.array(fs)


def score(settings, runs, settle: float, ahead: float, vp: VehicleParams) -> tuple[float, float, float, float]:
    err, err_ahead, err_mean, std = [], [], [], []
    for t, xs, us, fs, wind in runs:
        obs = DisturbanceObserver(vp, settings)
        n_ahead = int(round(ahead / (t[1] - t[0])))
        for k in range(len(t)):
            obs.update(t[k], xs[k], us[k])
            if t[k] >= settle:
                e = obs.estimate()
                err.append(e.force_n - fs[k])
                if k + n_ahead < len(t):
                    err_ahead.append(e.force_n - fs[k + 1:k + 1 + n_ahead].mean(axis=0))
                err_mean.append(e.force_n - wind)
                std.append(float(np.mean(e.std_n)))
    rms = lambda a: float(np.sqrt(np.mean(np.sum(np.square(a), axis=1))))  # noqa: E731
    return rms(np.array(err)), rms(np.array(err_ahead)), rms(np.array(err_mean)), float(np.mean(std))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--profiles', nargs='+', default=['gale', 'storm'])
    ap.add_argument('--seeds', nargs='+', type=int, default=[0, 1, 2])
    ap.add_argument('--duration', type=float, default=10.0)
    ap.add_argument('--settle', type=float, default=2.0)
    ap.add_argument('--ahead', type=float, default=1.0)
    ap.add_argument('--odometry', choices=('true', 'noisy'), default='true')
    ap.add_argument('--rate-std', nargs='+', type=float, default=[DEFAULTS.force_rate_std_n])
    ap.add_argument('--vel-std', nargs='+', type=float, default=[DEFAULTS.velocity_std_mps])
    ap.add_argument('--acc-std', nargs='+', type=float, default=[DEFAULTS.accel_std_mps2])
    a = ap.parse_args(argv)
    vp = VehicleParams()
    for name in a.profiles:
        runs = []
        for seed in a.seeds:
            dist = profile(name, seed)
            t, xs, us, fs = flight(dist, a.duration, vp)
            if a.odometry == 'noisy':
                proc = dist.process(vp.mass)            # the profile's odometry noise, its own seed
                xs = np.array([proc.measure(x) for x in xs])
            runs.append((t, xs, us, fs, np.array(dist.wind_force_n)))
        for q, r, acc in itertools.product(a.rate_std, a.vel_std, a.acc_std):
            s = dataclasses.replace(DEFAULTS, force_rate_std_n=q, velocity_std_mps=r, accel_std_mps2=acc)
            e, ea, em, sd = score(s, runs, a.settle, a.ahead, vp)
            print(f'{name:6s} odometry {a.odometry:5s} rate_std {q:5.2f} vel_std {r:5.3f} acc_std {acc:5.2f}: '
                  f'RMS vs true force {e:6.3f} N, vs next {a.ahead:g} s mean {ea:6.3f} N, vs constant wind '
                  f'{em:6.3f} N, claimed 1-sigma {sd:6.3f} N', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
