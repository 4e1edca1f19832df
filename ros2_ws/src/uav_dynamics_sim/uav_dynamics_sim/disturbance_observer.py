"""Disturbance observer: the external horizontal force on the vehicle, estimated from the measured
state (odometry) and the applied control, with its covariance.  Plain Python (no rclpy).

What it estimates: F = (F_x, F_y) [N], world frame (ENU), the force the vehicle's own model does
not produce -- the wind of the plant (:mod:`uav_dynamics_sim.disturbances`: constant force plus
Ornstein-Uhlenbeck gusts, added to the translational rows of (36) as F / m).  No z component:
the horizontal-flight model (33)-(36) has no altitude state (the lift (20) holds the altitude by
construction) and the plant's wind is horizontal, so a vertical force is neither in the model nor
observable from its state.

Model (the project's one copy of the equations, :mod:`uav_dynamics_sim._equations` through
:class:`uav_dynamics_sim.models.SaturatedSixDofModel`, the plant's vehicle): between two samples
t_{k-1}, t_k the velocity obeys the translational rows of (36),

    v' = h_v(attitude, v, u) + F / m,

h_v = lift at the measured attitude (projected as in (15); scaled down when the rotors saturate,
which is where the control u enters: the translational rows of (36) do not depend on u otherwise)
minus the drag K_d |v| v / m.  The filter state is s = (v_x, v_y, F_x, F_y); F is a random walk
(spectral density ``force_rate_std_n``^2 [N^2/s]); the prediction is one Heun step of the rows
above with the measured attitudes at both ends held as inputs; the measurement is the odometry
velocity with white noise ``velocity_std_mps``.  The innovation -- the measured velocity change
minus what the model predicts without the force estimate, i.e. the residual of (36) -- is the
force evidence.  The axes couple only through the shared attitude inputs; the covariance is the
full 4 x 4 one.

Assumptions: the force enters the translational dynamics additively (as the plant's wind model
does, ``DisturbanceProcess.xdot_extra``); the measured attitude is accurate (attitude noise enters
as ``accel_std_mps2``, a white acceleration error of the model); the control held over a sample
interval is the one applied (the plant's ``/uav/control`` carries the applied command).

Defaults (:data:`DEFAULTS`) measured against the plant (``tools/tune_disturbance_observer.py``: the
plant simulator tracking a 10 m/s line for 8 s under the ``gale`` and ``storm`` profiles of
isac_bringup/config/disturbances.yaml, seeds 0-2, 100 Hz states; RMS of |estimate - the plant's
true force (wind + gust)| after 2 s, grid rate_std 1/3/6/20, vel_std 0.02/0.1/0.25, acc_std
0.05/0.5).  Chosen: rate_std 6 N/sqrt(s), vel_std 0.25 m/s (the gale's odometry noise), acc_std
0.05 m/s^2: 2.38 N (gale, the noise-free state the plant node publishes), 2.94 N (gale with its
odometry noise: the best of the grid), 4.03 N (storm), and a claimed 1-sigma (2.4 N per axis)
that matches the measured per-axis error (1.7-2.9 N).  Faster settings follow the noise-free
state better (rate_std 20, vel_std 0.02: 0.84 / 1.44 N) but diverge on the gale's noisy
odometry (26.5 N) and claim 3.3 N for a 0.6 N error.  The floor is the gusts themselves: an
Ornstein-Uhlenbeck force moves ~0.5 N within one 10 ms sample (gale), and the force averaged
over the next 1 s differs from any present estimate by 3.8 N (gale) / 6.1 N (storm) RMS; the
constant wind is not separable from a gust of time constant 1-2 s within a flight (error against
it 7.0 / 8.4 N, the gusts' own size).  Under a constant force the model is exact: 1e-5 N.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from isac_common.vehicle import VehicleParams

from . import _equations as eq
from .models import SaturatedSixDofModel

__all__ = ['ObserverSettings', 'DEFAULTS', 'ForceEstimate', 'DisturbanceObserver']


@dataclass(frozen=True)
class ObserverSettings:
    """Noise parameters of :class:`DisturbanceObserver` (all > 0)."""

    force_rate_std_n: float = 6.0       # random-walk intensity of F [N / sqrt(s)]
    velocity_std_mps: float = 0.25      # odometry velocity noise [m/s]
    accel_std_mps2: float = 0.05        # model error of h_v [m/s^2] (white)
    initial_force_std_n: float = 30.0   # prior std of F [N] (prior mean 0)
    max_gap_s: float = 0.5              # a longer gap between samples restarts the velocity state

    def __post_init__(self) -> None:
        for name in ('force_rate_std_n', 'velocity_std_mps', 'accel_std_mps2', 'initial_force_std_n', 'max_gap_s'):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not v > 0:
                raise ValueError(f'disturbance observer {name!r}: expected a finite number > 0, got {v!r}')


DEFAULTS = ObserverSettings()


@dataclass(frozen=True)
class ForceEstimate:
    """The observer's estimate at time ``t`` (plan time [s])."""

    t: float
    force_n: np.ndarray          # (2,) F_x, F_y [N], world frame
    covariance_n2: np.ndarray    # (2, 2) [N^2]
    accel_mps2: np.ndarray       # (2,) F / m [m/s^2]
    samples: int                 # odometry samples taken

    @property
    def std_n(self) -> np.ndarray:
        return np.sqrt(np.diag(self.covariance_n2))


class DisturbanceObserver:
    """Kalman filter on s = (v_x, v_y, F_x, F_y) (module docstring).  ``update(t, x, u)`` takes one
    measured 6-DoF state (33) at time t and the control (34) applied since the previous sample;
    ``estimate()`` the present force estimate (None before the first sample)."""

    def __init__(self, params: Optional[VehicleParams] = None, settings: ObserverSettings = DEFAULTS) -> None:
        self.params = params if params is not None else VehicleParams()
        self.settings = settings
        self.model = SaturatedSixDofModel(self.params)     # the plant's rows of (36), no external term
        self._p = self.model.p
        self._eye4 = np.eye(4)
        self._q = np.diag([settings.accel_std_mps2 ** 2] * 2 + [settings.force_rate_std_n ** 2] * 2)   # per second
        self.mass = float(self.params.mass)
        self.reset()

    def reset(self) -> None:
        self.t: Optional[float] = None
        self.s = np.zeros(4)
        s0 = self.settings
        self.P = np.diag([s0.velocity_std_mps ** 2] * 2 + [s0.initial_force_std_n ** 2] * 2)
        self._x_prev: Optional[np.ndarray] = None
        self.samples = 0

    def _own_accel(self, x: np.ndarray, v: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(h_v, d h_v / d v diagonal) at the state x with velocity v (drag is per axis): the
        plant's rows ``_equations.eq6_accel_plant`` on scalars (the model's vectorised ``f`` costs
        ~10x more per sample, and the node runs this at the odometry rate)."""
        ax, ay = eq.eq6_accel_plant(float(v[0]), float(v[1]), *(float(c) for c in x[4:10]),
                                    float(u[0]), float(u[1]), float(u[2]), self._p)[:2]
        p = self.params
        return (np.array([float(ax), float(ay)]),
                np.array([-2.0 * p.k_dx * abs(float(v[0])), -2.0 * p.k_dy * abs(float(v[1]))]) / self.mass)

    def update(self, t: float, x: Sequence[float], u: Optional[Sequence[float]] = None) -> None:
        """One odometry sample: ``x`` the measured state (33) at plan time ``t``; ``u`` the control
        (u1, u2, u3) applied over (t_prev, t] (None: zero, the hover mix; it matters only when a
        rotor saturates).  Samples not later than the previous one are ignored."""
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        if x.shape != (10,) or not np.all(np.isfinite(x)):
            raise ValueError(f'disturbance observer: expected a finite 6-DoF state (10 values), got shape {x.shape}')
        t = float(t)
        uu = np.zeros(3) if u is None else np.asarray(u, dtype=np.float64).reshape(3)
        cfg = self.settings
        if self.t is None or t - self.t > cfg.max_gap_s:
            self.s[:2] = x[2:4]            # (re)start the velocity state at the measurement
            self.P[:2, :2] = np.eye(2) * cfg.velocity_std_mps ** 2
            self.P[:2, 2:] = self.P[2:, :2] = 0.0
            if self.t is not None:
                self.P[2:, 2:] += np.eye(2) * cfg.force_rate_std_n ** 2 * (t - self.t)
            self.t, self._x_prev = t, x
            self.samples += 1
            return
        dt = t - self.t
        if not dt > 0:
            return
        v, F = self.s[:2], self.s[2:]
        # predict: Heun step of v' = h_v + F/m with the attitudes measured at both ends
        a1, d1 = self._own_accel(self._x_prev, v, uu)
        v_e = v + dt * (a1 + F / self.mass)
        a2, d2 = self._own_accel(x, v_e, uu)
        v_p = v + 0.5 * dt * (a1 + a2) + dt * F / self.mass
        A = self._eye4.copy()
        A[0, 0] += dt * 0.5 * (d1[0] + d2[0])
        A[1, 1] += dt * 0.5 * (d1[1] + d2[1])
        A[0, 2] = A[1, 3] = dt / self.mass
        s_p = np.concatenate([v_p, F])
        P_p = A @ self.P @ A.T + self._q * dt
        # correct with the measured velocity (H = [I 0]); S is 2 x 2: its inverse written out
        r2 = cfg.velocity_std_mps ** 2
        a, b, c = P_p[0, 0] + r2, P_p[0, 1], P_p[1, 1] + r2
        det = a * c - b * b
        S_inv = np.array([[c, -b], [-b, a]]) / det
        K = P_p[:, :2] @ S_inv                        # (4, 2): P_p H^T S^-1
        self.s = s_p + K @ (x[2:4] - v_p)
        P = P_p - K @ P_p[:2, :]
        self.P = 0.5 * (P + P.T)
        self.t, self._x_prev = t, x
        self.samples += 1

    def estimate(self) -> Optional[ForceEstimate]:
        if self.t is None:
            return None
        F = self.s[2:].copy()
        return ForceEstimate(t=self.t, force_n=F, covariance_n2=self.P[2:, 2:].copy(), accel_mps2=F / self.mass,
                             samples=self.samples)
