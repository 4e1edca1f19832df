"""Where the ground users will be: a constant-velocity Kalman filter per user over their
position reports (beyond the paper: issue 26, users move and report late and noisy).

Model (per user, state s = (x, y, v_x, v_y), map frame):
    s(t + dt) = F(dt) s(t) + n,  F = [[I, dt I], [0, I]]
    n ~ N(0, Q(dt)),  Q = q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]]
the continuous white-acceleration model with spectral density ``q`` [m^2/s^3] on each axis (a
walker who turns by 90 deg at 1.5 m/s changes velocity by ~2.1 m/s; once every ~10 s that is
q ~ 2.1^2 / 10 ~ 0.45; the default 0.3 trades a slower turn for a smoother straight walk).  A report is a position measurement z = H s + e, H = [I 0], e ~ N(0, R) with R the
report's own covariance, applied at the report's ``report_stamp`` (when the user measured it), not
at its receipt: the latency is compensated by predicting from there.

The report covariance enters through the gain K = P H^T (H P H^T + R)^-1: a noisy report moves the
estimate less.  Beam design uses the predicted mean only (see docs: at 100 m altitude with 12
antennas a 2 m position error is small against the beam's width in cos(phi)).

Presence: a report with ``present`` false removes the user (absent: no beam) and forgets its
track; its next present report starts a new one.  A user never reported is unknown (the caller
uses the scenario's position).  A report older than the track's last update (out of order) is
ignored and counted.

Reports are applied by sim time (:class:`HeldReports`): a report is held until the flight's sim
time reaches its receipt stamp, so what a consumer knows at a given sim time does not depend on
when the message reached the process (runs stay reproducible).

No rclpy import: the beamformer node (online beams) and the planner node (receding windows) feed
it from isac/users, with the same parameters (``user_accel_psd``, ``user_initial_speed_std``; the
defaults below).
"""
from __future__ import annotations

import collections
import threading
from dataclasses import dataclass
from typing import Iterable

import numpy as np

from .simtime import SIM_TIME_OFFSET_S

__all__ = ['DEFAULT_ACCEL_PSD', 'DEFAULT_INITIAL_SPEED_STD', 'MAX_PENDING_REPORTS', 'UserTrack', 'UserPredictor',
           'HeldReports']

DEFAULT_ACCEL_PSD = 0.3          # q [m^2/s^3] per axis: a 1.5 m/s walker turning 90 deg (2.1 m/s) every ~10 s is q ~ 0.45
DEFAULT_INITIAL_SPEED_STD = 10.0  # [m/s]: prior std of each velocity component of a new track
MAX_PENDING_REPORTS = 10_000   # user-report messages held for their receipt time (2 Hz: 80 min)


def transition(dt: float) -> np.ndarray:
    """F(dt) of the constant-velocity model (4 x 4)."""
    f = np.eye(4)
    f[0, 2] = f[1, 3] = dt
    return f


def process_noise(dt: float, q: float) -> np.ndarray:
    """Q(dt) of the continuous white-acceleration model with spectral density ``q`` (4 x 4)."""
    a, b, c = dt ** 3 / 3.0, dt ** 2 / 2.0, dt
    return q * np.array([[a, 0, b, 0], [0, a, 0, b], [b, 0, c, 0], [0, b, 0, c]])


@dataclass
class UserTrack:
    """The filter of one user: state (4,), covariance (4, 4), at time ``t`` [s]."""

    t: float
    s: np.ndarray
    P: np.ndarray

    def predicted(self, t: float, q: float) -> tuple[np.ndarray, np.ndarray]:
        """(state, covariance) at time ``t`` (not stored; t may be before self.t: backwards)."""
        dt = t - self.t
        f = transition(dt)
        return f @ self.s, f @ self.P @ f.T + process_noise(abs(dt), q)


class UserPredictor:
    """Constant-velocity Kalman filters of ``num_users`` users over their position reports."""

    def __init__(self, num_users: int, accel_psd: float = DEFAULT_ACCEL_PSD,
                 initial_speed_std: float = DEFAULT_INITIAL_SPEED_STD) -> None:
        if num_users < 1:
            raise ValueError('num_users must be >= 1')
        if not (np.isfinite(accel_psd) and accel_psd >= 0):
            raise ValueError(f'accel_psd must be finite and >= 0, not {accel_psd!r}')
        if not (np.isfinite(initial_speed_std) and initial_speed_std > 0):
            raise ValueError(f'initial_speed_std must be finite and > 0, not {initial_speed_std!r}')
        self.num_users = int(num_users)
        self.q = float(accel_psd)
        self.v0 = float(initial_speed_std)
        self.tracks: list[UserTrack | None] = [None] * self.num_users
        self.known = np.zeros(self.num_users, bool)     # a report (present or not) was received
        self.present = np.ones(self.num_users, bool)
        self.out_of_order = 0

    @property
    def has_reports(self) -> bool:
        return bool(self.known.any())

    def update(self, user_id: int, present: bool, t: float, position: np.ndarray | None = None,
               covariance: np.ndarray | None = None) -> bool:
        """One report of user ``user_id`` measured at time ``t`` [s]; False if ignored (older
        than the track's last update)."""
        m = int(user_id)
        tr = self.tracks[m]
        if tr is not None and t < tr.t:
            self.out_of_order += 1
            return False
        self.known[m] = True
        if not present:
            self.present[m], self.tracks[m] = False, None
            return True
        z = np.asarray(position, float).reshape(2)
        R = np.asarray(covariance, float).reshape(2, 2)
        self.present[m] = True
        if tr is None:   # a new track: at the report, velocity unknown
            P = np.zeros((4, 4))
            P[:2, :2] = R
            P[2, 2] = P[3, 3] = self.v0 ** 2
            self.tracks[m] = UserTrack(t=float(t), s=np.r_[z, 0.0, 0.0], P=P)
            return True
        s, P = tr.predicted(t, self.q)
        S = P[:2, :2] + R                       # innovation covariance H P H^T + R
        K = np.linalg.solve(S.T, P[:, :2].T).T  # gain P H^T S^-1 (4 x 2)
        s = s + K @ (z - s[:2])
        IKH = np.eye(4)
        IKH[:, :2] -= K
        P = IKH @ P @ IKH.T + K @ R @ K.T       # Joseph form: stays symmetric PSD
        self.tracks[m] = UserTrack(t=float(t), s=s, P=0.5 * (P + P.T))
        return True

    def predict(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """At time ``t`` [s]: positions (M, 2) (NaN for users without a track), position
        covariances (M, 2, 2), present (M,) bool (absent: reported gone), tracked (M,) bool."""
        pos = np.full((self.num_users, 2), np.nan)
        cov = np.full((self.num_users, 2, 2), np.nan)
        tracked = np.zeros(self.num_users, bool)
        for m, tr in enumerate(self.tracks):
            if tr is not None:
                s, P = tr.predicted(t, self.q)
                pos[m], cov[m], tracked[m] = s[:2], P[:2, :2], True
        return pos, cov, self.present.copy(), tracked

    def positions_at(self, t: float, fallback: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions (M, 2), present (M,)) at time ``t``: the predicted position of a tracked
        user, ``fallback[m]`` (the scenario's) for a user never reported."""
        pos, _cov, present, tracked = self.predict(t)
        out = np.array(fallback, float, copy=True)
        out[tracked] = pos[tracked]
        return out, present

    def world_at(self, t: float, fallback: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(positions (M, 2), weights (M,), 0 = absent) at plan time ``t``: :meth:`positions_at`
        with ``weights`` (the scenario's rho_m) zeroed for the users reported absent."""
        pos, present = self.positions_at(t, fallback)
        return pos, np.where(present, np.asarray(weights, float), 0.0)


class HeldReports:
    """Report messages held until the flight reaches their receipt stamp, then fed (in order of
    receipt, each at its own report stamp) to ``predictor``.  ``hold`` may be called from another
    thread than ``apply``; the lock also covers the predictor while ``apply`` feeds it (read it
    under :attr:`lock` from a third thread)."""

    def __init__(self, predictor: UserPredictor, maxlen: int = MAX_PENDING_REPORTS) -> None:
        self.predictor = predictor
        self.lock = threading.Lock()
        self._pending: collections.deque = collections.deque(maxlen=int(maxlen))

    @property
    def pending(self) -> int:
        with self.lock:
            return len(self._pending)

    def hold(self, receipt_sim_s: float, reports: Iterable[tuple]) -> None:
        """One message's reports (isac_common.validation.user_reports tuples: user id, present,
        report stamp [s of sim time], position, covariance) received at sim time ``receipt_sim_s``."""
        with self.lock:
            self._pending.append((float(receipt_sim_s), list(reports)))

    def apply(self, until_sim_s: float) -> np.ndarray:
        """Feed the predictor the held reports received at or before sim time ``until_sim_s``;
        returns the ids of the users whose presence changed (left or rejoined) by them."""
        with self.lock:
            due = sorted((r for r in self._pending if r[0] <= until_sim_s + 1e-9), key=lambda r: r[0])
            if not due:
                return np.zeros(0, int)
            self._pending = collections.deque((r for r in self._pending if r[0] > until_sim_s + 1e-9),
                                              maxlen=self._pending.maxlen)
            before = self.predictor.present.copy()
            for _t, reports in due:
                for uid, present, t_sim, xy, cov in reports:
                    self.predictor.update(uid, present, t_sim - SIM_TIME_OFFSET_S, xy, cov)
            return np.flatnonzero(before != self.predictor.present)
