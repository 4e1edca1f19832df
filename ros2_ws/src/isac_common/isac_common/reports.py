"""The users' position reports as the UAV receives them (beyond the paper; issue 26).

Receipt ticks ``k = 0, 1, 2, ...`` at ``t_k = k period_s``. At tick k each user that does not drop
out (probability ``dropout``, independently per user and tick) delivers one report, measured at
``t_k - latency_s``: the true position then plus Gaussian noise of std ``noise_m`` per axis,
covariance ``noise_m^2 I`` (what the report says of itself: the noise model is known). A user out of
the service at the measurement time (churn) reports ``present = False`` and no position.

Deterministic from the mission seed: tick k draws from its own sub-stream of ``world.reports``
(:mod:`isac_common.seeds`), first M dropout uniforms then M x 2 standard normals, so the reports of a
tick never depend on which ticks were computed before (a node that skips or repeats ticks
publishes the same numbers). Plain module (no rclpy).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import seeds
from .world import World

DEFAULTS = {'period_s': 0.5, 'latency_s': 0.3, 'noise_m': 2.0, 'dropout': 0.0}   # 2 Hz, 0.3 s, 2 m, none


@dataclass(frozen=True)
class ReportModel:
    period_s: float = DEFAULTS['period_s']     # between receipts [s]
    latency_s: float = DEFAULTS['latency_s']   # receipt minus measurement time [s]
    noise_m: float = DEFAULTS['noise_m']       # position noise std per axis [m]
    dropout: float = DEFAULTS['dropout']       # probability that a user's report of a tick is lost

    def __post_init__(self) -> None:
        def number(name: str) -> float:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f'report {name} must be a finite number, not {v!r}')
            return float(v)
        if not number('period_s') > 0:
            raise ValueError(f'report period_s must be > 0, not {self.period_s!r}')
        for name in ('latency_s', 'noise_m'):
            if not number(name) >= 0:
                raise ValueError(f'report {name} must be >= 0, not {getattr(self, name)!r}')
        if not 0.0 <= number('dropout') <= 1.0:
            raise ValueError(f'report dropout must be in [0, 1], not {self.dropout!r}')

    def receipt_time(self, k: int) -> float:
        """Plan time of receipt tick ``k``."""
        return k * self.period_s

    def ticks_through(self, t: float) -> int:
        """How many ticks have their receipt at or before plan time ``t`` (0 before t = 0)."""
        if t < 0:
            return 0
        return int(math.floor(t / self.period_s + 1e-9)) + 1

    @property
    def covariance(self) -> np.ndarray:
        """The 2 x 2 covariance every report carries [m^2]."""
        return self.noise_m ** 2 * np.eye(2)


@dataclass(frozen=True)
class Report:
    user_id: int             # zero-based index into the scenario's users
    present: bool            # False: out of the service (no position: zeros)
    t_report: float          # plan time of the measurement (t_receipt - latency)
    t_receipt: float         # plan time of the receipt
    position: np.ndarray     # (2,) reported position [m]
    covariance: np.ndarray   # (2, 2) [m^2]


class Reporter:
    """The reports of ``world`` under ``model`` for the mission ``seed``."""

    def __init__(self, world: World, model: ReportModel = ReportModel(), seed: int = 0) -> None:
        self.world, self.model, self.seed = world, model, int(seed)
        seeds.stream(self.seed, 'world.reports')   # validates the seed

    def tick(self, k: int) -> list[Report]:
        """The reports received at tick ``k`` (>= 0), one per user that did not drop out, by id."""
        m, w = self.model, self.world
        t_rx = m.receipt_time(int(k))
        t_meas = t_rx - m.latency_s
        rng = seeds.stream(self.seed, 'world.reports', int(k))
        lost = rng.uniform(size=w.num_users) < m.dropout
        noise = rng.standard_normal((w.num_users, 2)) * m.noise_m
        truth, present = w.positions(t_meas), w.present(t_meas)
        cov = m.covariance
        out = []
        for i in range(w.num_users):
            if lost[i]:
                continue
            here = bool(present[i])
            out.append(Report(user_id=i, present=here, t_report=t_meas, t_receipt=t_rx,
                              position=truth[i] + noise[i] if here else np.zeros(2),
                              covariance=cov.copy() if here else np.zeros((2, 2))))
        return out

    def through(self, t: float, start: int = 0) -> list[tuple[int, list[Report]]]:
        """Ticks ``start ..`` with receipt at or before ``t``: [(k, reports)]."""
        return [(k, self.tick(k)) for k in range(start, self.model.ticks_through(t))]


def model_from_params(get: Any) -> ReportModel:
    """The report model of the world node's parameters (``report_period_s`` ...)."""
    return ReportModel(period_s=float(get('report_period_s')), latency_s=float(get('report_latency_s')),
                       noise_m=float(get('report_noise_m')), dropout=float(get('report_dropout')))
