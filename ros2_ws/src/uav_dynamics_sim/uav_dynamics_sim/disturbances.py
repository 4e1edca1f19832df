"""Disturbances of the plant (wind, gusts, odometry noise, motor lag): a seeded configuration and
the process that steps itself (as RotorPy keeps its wind models apart from the vehicle).

* :class:`Disturbances` is the frozen configuration (all off by default; the plant node's ROS
  parameters and the mission's disturbance profiles map onto its fields);
* :class:`DisturbanceProcess` is its state in one flight: ``step(h)`` advances the gusts and the
  motor lag over one physics step, ``xdot_extra`` is the force on the translational rows of (36)
  as an acceleration, ``applied(u_cmd)`` the lagged controls, ``measure(x)`` the noisy odometry.

Plain Python (no rclpy).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Callable, Mapping, Tuple

import numpy as np

from isac_common.vehicle import dataclass_from_mapping

__all__ = ['MAX_SEED', 'Disturbances', 'DisturbanceProcess']


MAX_SEED = 2 ** 63 - 1   # a ROS integer parameter (int64); numpy's generators take no negative seed


@dataclass(frozen=True)
class Disturbances:
    """Optional seeded disturbances (all off by default).

    Wind is a horizontal force [N] (constant + Ornstein-Uhlenbeck gusts of std ``gust_std_n`` and
    correlation time ``gust_tau_s``), added to the translational rows of (36).  Odometry noise is
    white Gaussian on the measured state.  Motor lag is a first-order lag of time constant
    ``motor_tau_s`` on the commanded controls u (a lumped stand-in for rotor-speed dynamics),
    stepped at the physics rate.
    """

    wind_force_n: Tuple[float, float] = (0.0, 0.0)
    gust_std_n: float = 0.0
    gust_tau_s: float = 2.0
    odom_pos_std_m: float = 0.0
    odom_vel_std_mps: float = 0.0
    odom_att_std_rad: float = 0.0
    odom_rate_std_radps: float = 0.0
    motor_tau_s: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        w = tuple(float(v) for v in self.wind_force_n)
        if len(w) != 2 or not all(math.isfinite(v) for v in w):
            raise ValueError(f"disturbance 'wind_force_n': expected 2 finite numbers, got {self.wind_force_n!r}")
        object.__setattr__(self, 'wind_force_n', w)
        for f in fields(self):
            if f.name in ('wind_force_n', 'seed'):
                continue
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ValueError(f'disturbance {f.name!r}: expected a finite number >= 0, got {v!r}')
            object.__setattr__(self, f.name, float(v))
        if not self.gust_tau_s > 0:
            raise ValueError("disturbance 'gust_tau_s': must be > 0")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"disturbance 'seed': expected an integer in 0..{MAX_SEED}, got {self.seed!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'Disturbances':
        return dataclass_from_mapping(cls, d, 'disturbances')

    @classmethod
    def from_params(cls, value: Callable[[str], Any]) -> 'Disturbances':
        """From the plant node's parameters, named as the fields (``wind_force_n`` ... ``seed``; the
        odometry attitude and rate noise are no node parameters)."""
        return cls(wind_force_n=tuple(value('wind_force_n')), gust_std_n=float(value('gust_std_n')),
                   gust_tau_s=float(value('gust_tau_s')), odom_pos_std_m=float(value('odom_pos_std_m')),
                   odom_vel_std_mps=float(value('odom_vel_std_mps')), motor_tau_s=float(value('motor_tau_s')),
                   seed=int(value('seed')))

    @property
    def has_noise(self) -> bool:
        return (self.odom_pos_std_m > 0 or self.odom_vel_std_mps > 0 or self.odom_att_std_rad > 0
                or self.odom_rate_std_radps > 0)

    @property
    def active(self) -> bool:
        return (self.wind_force_n != (0.0, 0.0) or self.gust_std_n > 0 or self.has_noise or self.motor_tau_s > 0)

    def process(self, mass: float) -> 'DisturbanceProcess':
        """A fresh process (seeded) for one flight of a vehicle of ``mass`` [kg]."""
        return DisturbanceProcess(self, mass)


class DisturbanceProcess:
    """The disturbances' state during one flight; see the module docstring.

    ``time_varying`` says whether ``step`` changes anything (gusts or motor lag): the plant then
    steps it at every physics step, else once per control period suffices.
    """

    def __init__(self, config: Disturbances, mass: float) -> None:
        self.config = config
        self.mass = float(mass)
        self.rng = np.random.default_rng(config.seed)
        self.gust = np.zeros(2)
        self._u = None                                   # lagged controls (None: not started)
        self.xdot_extra = np.zeros(10)
        self._stds = np.array([config.odom_pos_std_m] * 2 + [config.odom_vel_std_mps] * 2
                              + [config.odom_att_std_rad] * 3 + [config.odom_rate_std_radps] * 3)
        self.time_varying = config.gust_std_n > 0 or config.motor_tau_s > 0
        self._update_force()

    def _update_force(self) -> None:
        w = self.config.wind_force_n
        self.xdot_extra[2] = (w[0] + self.gust[0]) / self.mass
        self.xdot_extra[3] = (w[1] + self.gust[1]) / self.mass

    def step(self, h: float, u_cmd) -> None:
        """Advance gusts (exact OU transition over h) and motor lag (exact first-order step toward
        the held command ``u_cmd``) by one physics step of h seconds."""
        c = self.config
        if c.gust_std_n > 0:
            a = math.exp(-h / c.gust_tau_s)
            self.gust = a * self.gust + c.gust_std_n * math.sqrt(1.0 - a * a) * self.rng.standard_normal(2)
            self._update_force()
        u_cmd = np.asarray(u_cmd, dtype=np.float64)
        if c.motor_tau_s > 0:
            if self._u is None:
                self._u = np.zeros(3)                    # rotors start at the hover mix (u = 0)
            self._u += (1.0 - math.exp(-h / c.motor_tau_s)) * (u_cmd - self._u)
        else:
            self._u = u_cmd.copy()

    def applied(self, u_cmd) -> np.ndarray:
        """Controls the rotors deliver: the lagged state, or the command itself without lag."""
        if self.config.motor_tau_s > 0:
            return self._u.copy() if self._u is not None else np.zeros(3)
        return np.asarray(u_cmd, dtype=np.float64).copy()

    def measure(self, x) -> np.ndarray:
        """Odometry: the true state plus the configured white noise."""
        x = np.asarray(x, dtype=np.float64)
        if self.config.has_noise:
            return x + self._stds * self.rng.standard_normal(10)
        return x.copy()
