"""The plant simulator: ground truth of a flight, independent of the planner's grid.

The vehicle is (36) with every rotor saturated in [0, xi_max^2]
(:class:`~uav_dynamics_sim.models.SaturatedSixDofModel`); its physics is integrated with RK4
(``integrate.advance_held``, the one RK4 implementation) at ``physics_rate_hz`` (default 1 kHz),
never at the planner's ``VehicleParams.integration_step_s``.  The controller
(:mod:`.controller`) runs at its own rate (default 100 Hz) and its command is held over each
control period (zero-order hold).  Disturbances (:mod:`.disturbances`) step themselves at the
physics rate when they vary in time (gusts, motor lag).

Time in saturation: at the start of every physics step the demanded xi_i^2 of each rotor is
checked against [0, xi_max^2]; ``saturation_time_s`` is the time with any rotor clamped,
``rotor_saturation_time_s`` the time per rotor.  Plain Python (no rclpy).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from .controller import CascadedPidTracker, ControlOutput, TrackerGains
from .disturbances import Disturbances
from .integrate import advance_held, resolve_backend
from .models import SaturatedSixDofModel, SixDofModel
from .reference import FeedForward, Reference
from isac_common.vehicle import VehicleParams

__all__ = ['PlantSimulator', 'TrackingLog', 'simulate_tracking', 'DEFAULT_PHYSICS_RATE_HZ']

DEFAULT_PHYSICS_RATE_HZ = 1000.0


@dataclass
class TrackingLog:
    """Logs of a tracking run: N control periods, N+1 state samples at the control times."""

    t: np.ndarray              # (N+1,)
    x: np.ndarray              # (N+1, 10) true plant state
    u: np.ndarray              # (N, 3) command (saturated at U_max)
    u_applied: np.ndarray      # (N, 3) after the motor lag, at the end of each period
    saturated: np.ndarray      # (N, 3) bool, |u_i| hit U_i^max
    tilt_limited: np.ndarray   # (N,) bool, the tilt limit was active
    correction: np.ndarray     # (N, 3) u - u_ff
    x_ref: np.ndarray          # (N+1, 10) reference state at the control times
    feasible: np.ndarray       # (N,) bool, rotor speeds real and within U_max at the period start
    saturation_time_s: float = 0.0            # time with any rotor clamped [s]
    rotor_saturation_time_s: tuple = (0.0, 0.0, 0.0, 0.0)

    @property
    def position_error(self) -> np.ndarray:
        """Horizontal position error norm (N+1,) [m]."""
        return np.hypot(self.x[:, 0] - self.x_ref[:, 0], self.x[:, 1] - self.x_ref[:, 1])

    @property
    def rms_position_error(self) -> float:
        return float(np.sqrt(np.mean(self.position_error ** 2)))

    @property
    def any_saturation(self) -> bool:
        return bool(self.saturated.any() or self.tilt_limited.any() or self.saturation_time_s > 0)


class PlantSimulator:
    """Vehicle + controller + disturbances, stepped one control period at a time (the node's loop).

    ``step()`` measures the state (odometry noise), runs the controller, then integrates the
    control period in ``n_sub`` physics steps of ``h = 1 / physics_rate_hz`` with the command held
    (the motor lag and gusts stepped at every physics step).  ``saturate=False`` flies the
    unsaturated model (36) itself (a reference for tests).
    """

    def __init__(self, x0, params: Optional[VehicleParams] = None, tracker: Optional[CascadedPidTracker] = None,
                 disturbances: Optional[Disturbances] = None, t0: float = 0.0, backend: str = 'auto',
                 physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ, saturate: bool = True) -> None:
        self.params = params or (tracker.params if tracker is not None else VehicleParams())
        self.model = SaturatedSixDofModel(self.params) if saturate else SixDofModel(self.params)
        self.tracker = tracker
        self.dist = disturbances or Disturbances()
        self.proc = self.dist.process(self.params.mass)
        self.backend = resolve_backend(self.model, backend)
        period = tracker.period if tracker is not None else 1.0 / TrackerGains().rate_hz
        if not (isinstance(physics_rate_hz, (int, float)) and physics_rate_hz > 0):
            raise ValueError(f'plant physics_rate_hz: must be > 0, got {physics_rate_hz!r}')
        h = 1.0 / float(physics_rate_hz)
        n_sub = int(round(period / h))
        if n_sub < 1 or abs(n_sub * h - period) > 1e-9 * period:
            raise ValueError(f'control period {period} s is not a multiple of the physics step {h} s '
                             f'(physics_rate_hz {physics_rate_hz} / control rate must be an integer)')
        self.period = period
        self.h = h
        self.n_sub = n_sub
        x0 = np.asarray(x0, dtype=np.float64).reshape(-1)
        if x0.shape != (10,) or not np.all(np.isfinite(x0)):
            raise ValueError(f'plant x0: expected 10 finite values (state (33)), got shape {x0.shape}')
        self.x = x0.copy()
        self.t0 = float(t0)
        self.k = 0                       # control periods done; t = t0 + k * period (no drift)
        self.clamped = np.zeros(5, dtype=np.int64)   # physics steps with rotor i / any rotor clamped
        self._log_t = [self.t0]
        self._log_x = [self.x.copy()]
        self._log_u, self._log_ua, self._log_sat, self._log_tilt, self._log_corr = [], [], [], [], []
        self.last_output: Optional[ControlOutput] = None
        self.last_applied = np.zeros(3)

    @property
    def t(self) -> float:
        return self.t0 + self.k * self.period

    @property
    def saturation_time_s(self) -> float:
        """Time with at least one rotor clamped to [0, xi_max^2] so far [s]."""
        return float(self.clamped[4] * self.h)

    @property
    def rotor_saturation_time_s(self) -> tuple:
        return tuple(float(c * self.h) for c in self.clamped[:4])

    def measure(self) -> np.ndarray:
        """Odometry: the true state plus the configured noise."""
        return self.proc.measure(self.x)

    def step(self, u_override: Optional[Sequence[float]] = None) -> np.ndarray:
        """Advance one control period; returns the new true state (a copy)."""
        t = self.t
        if u_override is not None:
            u = tuple(float(v) for v in u_override)
            out = ControlOutput(u=u, u_unsat=u, saturated=(False, False, False), tilt_limited=False,
                                attitude_desired=(0.0, 0.0, 0.0), correction=(0.0, 0.0, 0.0))
        else:
            if self.tracker is None:
                raise RuntimeError('plant: no tracker and no u_override')
            out = self.tracker.compute(t, self.measure().tolist(), self.period)
        self.last_output = out
        u_cmd = np.array(out.u, dtype=np.float64)
        proc = self.proc
        x = self.x
        if proc.time_varying:
            for _ in range(self.n_sub):
                proc.step(self.h, u_cmd)
                ua = proc.applied(u_cmd)
                x = advance_held(self.model, x, ua, self.h, 1, proc.xdot_extra, self.clamped, self.backend)
        else:
            ua = u_cmd
            x = advance_held(self.model, x, ua, self.h, self.n_sub, proc.xdot_extra, self.clamped, self.backend)
        self.last_applied = np.asarray(ua, dtype=np.float64)
        self.x = x
        self.k += 1
        self._log_t.append(self.t)
        self._log_x.append(x.copy())
        self._log_u.append(out.u)
        self._log_ua.append(tuple(self.last_applied))
        self._log_sat.append(out.saturated)
        self._log_tilt.append(out.tilt_limited)
        self._log_corr.append(out.correction)
        return x.copy()

    def run(self, duration: float) -> TrackingLog:
        n = int(round(duration / self.period))
        for _ in range(n):
            self.step()
        return self.log()

    def log(self) -> TrackingLog:
        t = np.array(self._log_t)
        x = np.array(self._log_x)
        u = np.array(self._log_u, dtype=np.float64).reshape(-1, 3)
        ua = np.array(self._log_ua, dtype=np.float64).reshape(-1, 3)
        ref = self.tracker if self.tracker is not None and self.tracker.reference is not None else None
        x_ref = np.array([ref.reference_state(tt) for tt in t]) if ref is not None else np.full_like(x, np.nan)
        feas = (SixDofModel(self.params).control_feasibility(x[:-1], ua).feasible if len(ua)
                else np.zeros(0, dtype=bool))
        return TrackingLog(t=t, x=x, u=u, u_applied=ua,
                           saturated=np.array(self._log_sat, dtype=bool).reshape(-1, 3),
                           tilt_limited=np.array(self._log_tilt, dtype=bool),
                           correction=np.array(self._log_corr, dtype=np.float64).reshape(-1, 3),
                           x_ref=x_ref, feasible=feas, saturation_time_s=self.saturation_time_s,
                           rotor_saturation_time_s=self.rotor_saturation_time_s)


def simulate_tracking(x0, duration: float, reference: Optional[Reference] = None,
                      params: Optional[VehicleParams] = None, gains: Optional[TrackerGains] = None,
                      feedforward: Optional[FeedForward] = None, disturbances: Optional[Disturbances] = None,
                      backend: str = 'auto', yaw_hold: Optional[float] = None,
                      physics_rate_hz: float = DEFAULT_PHYSICS_RATE_HZ, saturate: bool = True) -> TrackingLog:
    """Fly the plant from x0 for ``duration`` s with the cascaded PID tracking ``reference``
    (planned states when ``feedforward`` is given) and return the logs."""
    params = params or VehicleParams()
    tracker = CascadedPidTracker(params, gains, reference, feedforward, yaw_hold=yaw_hold)
    sim = PlantSimulator(x0, params, tracker, disturbances, t0=reference.t_start if reference is not None else 0.0,
                         backend=backend, physics_rate_hz=physics_rate_hz, saturate=saturate)
    return sim.run(duration)
