"""Cascaded PID tracker on the 6-DoF plant (paper Fig. 7) and the plant simulator.

Structure (all plain Python, no rclpy; the ROS plant node drives :class:`PlantSimulator`):

* outer loop: position/velocity PID -> desired horizontal acceleration (+ reference acceleration
  feed-forward);
* inversion of the translational rows of (36) at the current yaw gamma and velocity:
  b = a + K_d|v|v/m,  b_x cos(gamma) + b_y sin(gamma) = g tan(eta),
  b_x sin(gamma) - b_y cos(gamma) = g tan(zeta)/cos(eta)  -> desired roll zeta, pitch eta;
  the total tilt is limited by |b| <= g tan(max_tilt) (|b| = g tan(tilt) exactly);
* attitude loop: PID on roll/pitch giving angular accelerations, mapped to u1, u2 through
  I_xx/(l K_p), I_yy/(l K_p) with the known Coriolis/gyroscopic/friction torques of (36)
  compensated; yaw hold through u3 = I_zz alpha/K_m (+ compensation);
* saturation |u_i| <= U_i^max (38a), clamping anti-windup on every integrator.

With a 6-DoF control profile (slot_times, values) and the planned states, the tracker applies
u_ff(t) and the PID only corrects the error against the planned state: an exact replay gives
exactly zero correction.

The plant integrates (36) with the same RK4 code as the planner (``integrate``), at
``VehicleParams.integration_step_s``; the control is held over each control period.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, fields
from typing import Any, Mapping, Optional, Sequence, Tuple

import numpy as np

from . import _equations as eq
from . import _kernels
from .integrate import resolve_backend, rollout
from .models import SixDofModel
from isac_common.vehicle import VehicleParams

__all__ = ['TrackerGains', 'Disturbances', 'Reference', 'FeedForward', 'CascadedPidTracker', 'PlantSimulator',
           'TrackingLog', 'simulate_tracking', 'trim_attitude', 'circle_reference', 'corner_reference',
           'plan_from_profile']

_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """Angle to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


def _dataclass_from_dict(cls, d: Mapping[str, Any], what: str):
    if not isinstance(d, Mapping):
        raise ValueError(f'{what}: expected a mapping, got {type(d).__name__}')
    names = {f.name: f for f in fields(cls)}
    kw = {}
    for k, v in d.items():
        if k not in names:
            raise ValueError(f'{what}: unknown key {k!r} (known: {", ".join(sorted(names))})')
        kw[k] = v
    return cls(**kw)


@dataclass(frozen=True)
class TrackerGains:
    """Gains and limits of the cascaded PID (SI units; angles in rad).

    Defaults: outer PID poles at a triple s = -1.2 rad/s ((s + 1.2)^3: no slow integrator mode),
    attitude loop ~15 rad/s critically damped, yaw ~3 rad/s (K_m U3max/I_zz is only ~2.3 rad/s^2,
    so yaw is slow by design).
    """

    kp_pos: float = 4.32          # [1/s^2]  3 a^2
    kd_pos: float = 3.6           # [1/s]    3 a, on velocity error
    ki_pos: float = 1.728         # [1/s^3]  a^3
    i_pos_limit: float = 3.0      # max |ki_pos * integral| [m/s^2]
    kp_att: float = 225.0         # [1/s^2]
    kd_att: float = 30.0          # [1/s]
    ki_att: float = 0.0           # [1/s^3] (off: the model terms are compensated)
    i_att_limit: float = 5.0      # max |ki_att * integral| [rad/s^2]
    kp_yaw: float = 9.0
    kd_yaw: float = 6.0
    max_tilt_rad: float = 1.3     # total tilt limit; 30 m/s level flight needs ~1.28 rad (drag)
    rate_hz: float = 100.0        # control rate

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f'tracker gain {f.name!r}: expected a finite number, got {v!r}')
            if v < 0:
                raise ValueError(f'tracker gain {f.name!r}: must be >= 0, got {v!r}')
            object.__setattr__(self, f.name, float(v))
        if not 0.0 < self.max_tilt_rad < math.pi / 2:
            raise ValueError(f"tracker gain 'max_tilt_rad': must be in (0, pi/2), got {self.max_tilt_rad!r}")
        if not self.rate_hz > 0:
            raise ValueError(f"tracker gain 'rate_hz': must be > 0, got {self.rate_hz!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'TrackerGains':
        return _dataclass_from_dict(cls, d, 'tracker')

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Disturbances:
    """Optional seeded disturbances (all off by default).

    Wind is a horizontal force [N] (constant + Ornstein-Uhlenbeck gusts of std ``gust_std_n`` and
    correlation time ``gust_tau_s``), added to the translational rows of (36).  Odometry noise is
    white Gaussian on the measured state.  Motor lag is a first-order lag of time constant
    ``motor_tau_s`` on the applied controls u (a lumped stand-in for rotor-speed dynamics).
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
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"disturbance 'seed': expected an integer, got {self.seed!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'Disturbances':
        return _dataclass_from_dict(cls, d, 'disturbances')

    @property
    def has_noise(self) -> bool:
        return (self.odom_pos_std_m > 0 or self.odom_vel_std_mps > 0 or self.odom_att_std_rad > 0
                or self.odom_rate_std_radps > 0)

    @property
    def active(self) -> bool:
        return (self.wind_force_n != (0.0, 0.0) or self.gust_std_n > 0 or self.has_noise or self.motor_tau_s > 0)


def trim_attitude(acc_xy, vel_xy, yaw, params: VehicleParams, max_tilt: Optional[float] = None):
    """Invert the translational rows of (36) (sec(eta) form): roll zeta and pitch eta that give the
    horizontal acceleration ``acc_xy`` at velocity ``vel_xy`` and yaw ``yaw``.  Vectorised.

    Returns (roll, pitch, limited) where ``limited`` marks samples whose demanded tilt exceeded
    ``max_tilt`` and was scaled back (direction kept).
    """
    acc_xy = np.asarray(acc_xy, dtype=np.float64)
    vel_xy = np.asarray(vel_xy, dtype=np.float64)
    g = params.g
    bx = acc_xy[..., 0] + params.k_dx * np.abs(vel_xy[..., 0]) * vel_xy[..., 0] / params.mass
    by = acc_xy[..., 1] + params.k_dy * np.abs(vel_xy[..., 1]) * vel_xy[..., 1] / params.mass
    limited = np.zeros(np.shape(bx), dtype=bool)
    if max_tilt is not None:
        bmax = g * math.tan(max_tilt)
        nb = np.hypot(bx, by)
        limited = nb > bmax
        scale = np.where(limited, bmax / np.maximum(nb, 1e-300), 1.0)
        bx = bx * scale
        by = by * scale
    cg = np.cos(yaw)
    sg = np.sin(yaw)
    pitch = np.arctan((bx * cg + by * sg) / g)
    roll = np.arctan(np.cos(pitch) * (bx * sg - by * cg) / g)
    return roll, pitch, limited


class Reference:
    """Time-interpolated waypoint reference (linear interpolation between samples, held at the ends).

    ``t`` (N,) strictly increasing; ``position`` (N, 2) (a third z column is ignored: horizontal
    flight); ``velocity``/``acceleration`` (N, 2) default to finite differences of the position;
    ``attitude`` (N, 3) (roll, pitch, yaw) is optional (None when the planning model has none, e.g.
    P0/P1); ``attitude_rate`` defaults to finite differences of ``attitude``.  A query within 1e-9 s
    of a sample returns that sample exactly (so replaying a plan on its own grid is exact).
    """

    _SNAP = 1e-9

    def __init__(self, t, position, velocity=None, acceleration=None, attitude=None, attitude_rate=None) -> None:
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        pos = np.asarray(position, dtype=np.float64)
        if pos.ndim != 2 or pos.shape[0] != t.shape[0] or pos.shape[1] not in (2, 3):
            raise ValueError(f'reference position: expected shape ({t.shape[0]}, 2|3), got {pos.shape}')
        if t.shape[0] < 2:
            raise ValueError('reference t: need at least 2 samples')
        if not np.all(np.diff(t) > 0):
            raise ValueError('reference t: must be strictly increasing')
        pos = pos[:, :2]
        vel = np.gradient(pos, t, axis=0) if velocity is None else self._xy(velocity, t, 'velocity')
        acc = np.gradient(vel, t, axis=0) if acceleration is None else self._xy(acceleration, t, 'acceleration')
        self.has_attitude = attitude is not None
        if attitude is not None:
            att = np.asarray(attitude, dtype=np.float64)
            if att.shape != (t.shape[0], 3):
                raise ValueError(f'reference attitude: expected shape ({t.shape[0]}, 3), got {att.shape}')
            att = att.copy()
            att[:, 2] = np.unwrap(att[:, 2])   # interpolate yaw without 2 pi jumps
            rate = (np.gradient(att, t, axis=0) if attitude_rate is None
                    else np.asarray(attitude_rate, dtype=np.float64).reshape(t.shape[0], 3))
        else:
            att = np.zeros((t.shape[0], 3))
            rate = np.zeros((t.shape[0], 3))
        ang_acc = np.gradient(rate, t, axis=0)
        for name, a in (('position', pos), ('velocity', vel), ('acceleration', acc), ('attitude', att),
                        ('attitude_rate', rate)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f'reference {name}: must be finite')
        self.t = t
        # Columns: pos 0:2, vel 2:4, acc 4:6, att 6:9, rate 9:12, angular acceleration 12:15.
        self.data = np.ascontiguousarray(np.hstack([pos, vel, acc, att, rate, ang_acc]))
        self._tl = t.tolist()
        self._rows = self.data.tolist()

    @staticmethod
    def _xy(a, t, name):
        a = np.asarray(a, dtype=np.float64)
        if a.ndim != 2 or a.shape[0] != t.shape[0] or a.shape[1] not in (2, 3):
            raise ValueError(f'reference {name}: expected shape ({t.shape[0]}, 2|3), got {a.shape}')
        return a[:, :2]

    @property
    def position(self) -> np.ndarray:
        return self.data[:, 0:2]

    @property
    def velocity(self) -> np.ndarray:
        return self.data[:, 2:4]

    @property
    def acceleration(self) -> np.ndarray:
        return self.data[:, 4:6]

    @property
    def attitude(self) -> np.ndarray:
        return self.data[:, 6:9]

    @property
    def attitude_rate(self) -> np.ndarray:
        return self.data[:, 9:12]

    @property
    def t_start(self) -> float:
        return self._tl[0]

    @property
    def t_end(self) -> float:
        return self._tl[-1]

    def sample(self, t: float) -> list:
        """Interpolated row [px, py, vx, vy, ax, ay, roll, pitch, yaw, p, q, r, p', q', r'] (floats)."""
        tl = self._tl
        if t <= tl[0]:
            return list(self._rows[0])
        if t >= tl[-1]:
            return list(self._rows[-1])
        i = bisect.bisect_right(tl, t) - 1
        t0 = tl[i]
        t1 = tl[i + 1]
        if t - t0 <= self._SNAP:
            return list(self._rows[i])
        if t1 - t <= self._SNAP:
            return list(self._rows[i + 1])
        w = (t - t0) / (t1 - t0)
        r0 = self._rows[i]
        r1 = self._rows[i + 1]
        return [a + w * (b - a) for a, b in zip(r0, r1)]

    def state6(self, t: float) -> np.ndarray:
        """6-DoF state (33) of the reference at time t (attitude zero if the reference has none)."""
        r = self.sample(t)
        return np.array(r[0:4] + r[6:12])

    @classmethod
    def from_states(cls, t, states, params: VehicleParams, controls_of_step=None) -> 'Reference':
        """Reference from 6-DoF states (N, 10) (e.g. a planned rollout).  The acceleration is taken
        from the model (36) with ``controls_of_step`` (N-1, 3) if given, else finite differences."""
        x = np.asarray(states, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != 10:
            raise ValueError(f'reference states: expected shape (N, 10), got {x.shape}')
        acc = None
        if controls_of_step is not None:
            u = np.asarray(controls_of_step, dtype=np.float64)
            u = np.vstack([u, u[-1:]])   # the last state keeps the last control
            xd = SixDofModel(params).f(x, u)
            acc = xd[:, 2:4]
            ang = xd[:, 7:10]
        ref = cls(t, x[:, 0:2], x[:, 2:4], acc, x[:, 4:7], x[:, 7:10])
        if controls_of_step is not None:
            ref.data[:, 12:15] = ang   # exact angular acceleration of the plan
            ref._rows = ref.data.tolist()
        return ref


class FeedForward:
    """Piecewise-constant 6-DoF control profile (39): u(t) = values[n] on [slot_times[n], slot_times[n+1])."""

    def __init__(self, slot_times, values) -> None:
        st = np.asarray(slot_times, dtype=np.float64).reshape(-1)
        v = np.asarray(values, dtype=np.float64)
        P = st.shape[0] - 1
        if P < 1 or not np.all(np.diff(st) > 0):
            raise ValueError('feed-forward slot_times: need P+1 >= 2 strictly increasing times')
        if v.size == P * 3 and v.ndim == 1:
            v = v.reshape(P, 3)
        if v.shape != (P, 3):
            raise ValueError(f'feed-forward values: expected shape ({P}, 3), got {v.shape}')
        if not np.all(np.isfinite(v)):
            raise ValueError('feed-forward values: must be finite')
        self.slot_times = st
        self.values = v
        self._st = st.tolist()
        self._vals = v.tolist()

    def slot_index(self, t: float) -> int:
        i = bisect.bisect_right(self._st, t) - 1
        return min(max(i, 0), len(self._vals) - 1)

    def u_at(self, t: float) -> list:
        """Control in force at time t (held after the last slot)."""
        return list(self._vals[self.slot_index(t)])


def plan_from_profile(slot_times, values, initial_state, params: Optional[VehicleParams] = None,
                      integration_step_s: Optional[float] = None, backend: str = 'auto'
                      ) -> Tuple[FeedForward, Reference]:
    """Planned 6-DoF trajectory of a control profile (as in ``isac_msgs/ControlProfile``): roll out
    (40) with RK4 at ``integration_step_s`` and return (feed-forward, planned-state reference)."""
    params = params or VehicleParams()
    h = float(integration_step_s or params.integration_step_s)
    ff = FeedForward(slot_times, values)
    st = ff.slot_times
    durations = np.diff(st)
    model = SixDofModel(params)
    K = np.rint(durations / h).astype(int)
    if np.any(K < 1) or np.any(np.abs(K * h - durations) > 1e-9 * np.maximum(1.0, durations)):
        raise ValueError(f'control profile: slot durations must be multiples of the integration step {h}')
    x0 = np.asarray(initial_state, dtype=np.float64)
    if np.all(K == K[0]) and np.allclose(durations, durations[0], rtol=0, atol=1e-12):
        ro = rollout(model, x0, ff.values, float(durations[0]), int(K[0]), backend=backend)
        t = st[0] + ro.t
        xs = ro.x
        u_steps = ro.u_of_step
    else:   # non-uniform slots: one rollout per slot
        ts, xl, ul = [np.array([st[0]])], [x0[None, :]], []
        xc = x0
        for n in range(len(durations)):
            ro = rollout(model, xc, ff.values[n:n + 1], float(durations[n]), int(K[n]), backend=backend)
            ts.append(st[n] + ro.t[1:])
            xl.append(ro.x[1:])
            ul.append(ro.u_of_step)
            xc = ro.x[-1]
        t, xs, u_steps = np.concatenate(ts), np.vstack(xl), np.vstack(ul)
    return ff, Reference.from_states(t, xs, params, controls_of_step=u_steps)


@dataclass
class ControlOutput:
    """One tracker evaluation."""

    u: Tuple[float, float, float]          # saturated command
    u_unsat: Tuple[float, float, float]
    saturated: Tuple[bool, bool, bool]
    tilt_limited: bool
    attitude_desired: Tuple[float, float, float]
    correction: Tuple[float, float, float]  # u - u_ff (equals u when there is no feed-forward)


class CascadedPidTracker:
    """Cascaded PID of the module docstring.  ``compute(t, x_measured)`` once per control period."""

    def __init__(self, params: Optional[VehicleParams] = None, gains: Optional[TrackerGains] = None,
                 reference: Optional[Reference] = None, feedforward: Optional[FeedForward] = None,
                 yaw_hold: Optional[float] = None) -> None:
        self.params = params or VehicleParams()
        self.gains = gains or TrackerGains()
        if feedforward is not None and (reference is None or not reference.has_attitude):
            raise ValueError('tracker: feed-forward needs the planned 6-DoF states as reference (plan_from_profile)')
        self.reference = reference
        self.feedforward = feedforward
        self.yaw_hold = yaw_hold
        self.period = 1.0 / self.gains.rate_hz
        self._p = eq.param_vector(self.params)
        self._trim: Optional[Reference] = None
        self.reset()

    def reset(self) -> None:
        self._ipos = [0.0, 0.0]
        self._iatt = [0.0, 0.0]
        self._lam = 0.0
        self._tilt_limited_prev = False
        self._sat_prev = (False, False, False)

    def set_reference(self, reference: Reference, feedforward: Optional[FeedForward] = None) -> None:
        if feedforward is not None and not reference.has_attitude:
            raise ValueError('tracker: feed-forward needs the planned 6-DoF states as reference')
        self.reference = reference
        self.feedforward = feedforward
        self._trim = None
        self.reset()

    def _trim_reference(self, yaw: float) -> Reference:
        """Attitude feed-forward for references without attitude: trim roll/pitch of (36) along the
        reference at the held yaw, differentiated for the desired rates."""
        ref = self.reference
        roll, pitch, _ = trim_attitude(ref.acceleration, ref.velocity, yaw, self.params, self.gains.max_tilt_rad)
        att = np.column_stack([roll, pitch, np.full_like(roll, yaw)])
        return Reference(ref.t, ref.position, ref.velocity, ref.acceleration, att)

    def _invert(self, ax: float, ay: float, vx: float, vy: float, yaw: float):
        prm = self.params
        g = prm.g
        bx = ax + prm.k_dx * abs(vx) * vx / prm.mass
        by = ay + prm.k_dy * abs(vy) * vy / prm.mass
        bmax = g * math.tan(self.gains.max_tilt_rad)
        nb = math.hypot(bx, by)
        limited = nb > bmax
        if limited:
            s = bmax / nb
            bx *= s
            by *= s
        cg = math.cos(yaw)
        sg = math.sin(yaw)
        pitch = math.atan((bx * cg + by * sg) / g)
        roll = math.atan(math.cos(pitch) * (bx * sg - by * cg) / g)
        return roll, pitch, limited

    def _torques(self, wr: float, wp: float, wy: float, lam: float):
        """Known non-control torques of (36): Coriolis, gyroscopic (18), friction (19)."""
        prm = self.params
        tr = (prm.i_yy - prm.i_zz) * wp * wy + prm.i_m * lam * wp - prm.k_dmx * abs(wr) * wr
        tp = (prm.i_zz - prm.i_xx) * wr * wy - prm.i_m * lam * wr - prm.k_dmy * abs(wp) * wp
        ty = (prm.i_xx - prm.i_yy) * wr * wp - prm.k_dmz * abs(wy) * wy
        return tr, tp, ty

    def _lambda(self, roll: float, pitch: float, u: Sequence[float]) -> float:
        if _kernels.AVAILABLE:
            return _kernels.lambda_scalar(roll, pitch, u[0], u[1], u[2], self._p)
        return float(eq.eq6_lambda(roll, pitch, u[0], u[1], u[2], self._p))

    def compute(self, t: float, x: Sequence[float], dt: Optional[float] = None) -> ControlOutput:
        """Control for the period starting at t from the (measured) state x (33)."""
        if self.reference is None:
            raise RuntimeError('tracker: no reference set')
        g_ = self.gains
        prm = self.params
        dt = self.period if dt is None else dt
        X, Y, vx, vy, roll, pitch, yaw, wr, wp, wy = (float(v) for v in x)
        if self.yaw_hold is None:
            self.yaw_hold = yaw
        r = self.reference.sample(t)
        ff = self.feedforward is not None
        if not self.reference.has_attitude:
            if self._trim is None:
                self._trim = self._trim_reference(self.yaw_hold)
            ra = self._trim.sample(t)
            att_ref, rate_ref, angacc_ref = ra[6:9], ra[9:12], ra[12:15]
        else:
            att_ref, rate_ref, angacc_ref = r[6:9], r[9:12], r[12:15]

        # ---- outer loop: position / velocity PID -> acceleration correction
        ex = r[0] - X
        ey = r[1] - Y
        evx = r[2] - vx
        evy = r[3] - vy
        dax = g_.kp_pos * ex + g_.kd_pos * evx + g_.ki_pos * self._ipos[0]
        day = g_.kp_pos * ey + g_.kd_pos * evy + g_.ki_pos * self._ipos[1]
        roll_c, pitch_c, limited = self._invert(r[4] + dax, r[5] + day, vx, vy, yaw)
        if ff:
            # Difference form: zero acceleration correction gives exactly the planned attitude.
            roll0, pitch0, _ = self._invert(r[4], r[5], vx, vy, yaw)
            roll_d = att_ref[0] + (roll_c - roll0)
            pitch_d = att_ref[1] + (pitch_c - pitch0)
        else:
            roll_d, pitch_d = roll_c, pitch_c
        yaw_d = att_ref[2] if (self.reference.has_attitude or ff) else self.yaw_hold
        # Clamping anti-windup: freeze the integral while the tilt limit is active, unless the
        # error would unwind it; cap its contribution.
        for i, e in ((0, ex), (1, ey)):
            if not limited or e * self._ipos[i] < 0.0:
                self._ipos[i] += e * dt
            if g_.ki_pos > 0.0:
                lim = g_.i_pos_limit / g_.ki_pos
                self._ipos[i] = min(max(self._ipos[i], -lim), lim)

        # ---- attitude loop: PID on roll/pitch, PD on yaw -> angular accelerations
        e_r = roll_d - roll
        e_p = pitch_d - pitch
        e_y = _wrap(yaw_d - yaw)
        al_r = angacc_ref[0] + g_.kp_att * e_r + g_.kd_att * (rate_ref[0] - wr) + g_.ki_att * self._iatt[0]
        al_p = angacc_ref[1] + g_.kp_att * e_p + g_.kd_att * (rate_ref[1] - wp) + g_.ki_att * self._iatt[1]
        al_y = angacc_ref[2] + g_.kp_yaw * e_y + g_.kd_yaw * (rate_ref[2] - wy)
        lkp = prm.arm_length * prm.k_p
        if ff:
            u_ff = self.feedforward.u_at(t + 0.5 * dt)   # the slot in force during this period
            lam_ff = self._lambda(att_ref[0], att_ref[1], u_ff)
            # u = u_ff + (I (alpha - alpha_plan) + T(x_plan) - T(x)) / gain: zero at exact replay.
            t0 = self._torques(rate_ref[0], rate_ref[1], rate_ref[2], lam_ff)
            t1 = self._torques(wr, wp, wy, lam_ff)
            c1 = (prm.i_xx * (al_r - angacc_ref[0]) + t0[0] - t1[0]) / lkp
            c2 = (prm.i_yy * (al_p - angacc_ref[1]) + t0[1] - t1[1]) / lkp
            c3 = (prm.i_zz * (al_y - angacc_ref[2]) + t0[2] - t1[2]) / prm.k_m
            u_raw = (u_ff[0] + c1, u_ff[1] + c2, u_ff[2] + c3)
        else:
            u_ff = [0.0, 0.0, 0.0]
            tr, tp, ty = self._torques(wr, wp, wy, self._lam)
            u_raw = ((prm.i_xx * al_r - tr) / lkp, (prm.i_yy * al_p - tp) / lkp, (prm.i_zz * al_y - ty) / prm.k_m)
        umax = prm.u_max
        u = tuple(min(max(u_raw[i], -umax[i]), umax[i]) for i in range(3))
        sat = tuple(u[i] != u_raw[i] for i in range(3))
        for i, e in ((0, e_r), (1, e_p)):
            # integrate only if unsaturated or if the error drives the output back inside the bound
            if not sat[i] or (e * u_raw[i] < 0.0):
                self._iatt[i] += e * dt
            if g_.ki_att > 0.0:
                lim = g_.i_att_limit / g_.ki_att
                self._iatt[i] = min(max(self._iatt[i], -lim), lim)
        self._lam = self._lambda(roll, pitch, u)
        corr = (u[0] - u_ff[0], u[1] - u_ff[1], u[2] - u_ff[2])
        return ControlOutput(u=u, u_unsat=u_raw, saturated=sat, tilt_limited=limited,
                             attitude_desired=(roll_d, pitch_d, yaw_d), correction=corr)


@dataclass
class TrackingLog:
    """Logs of a tracking run: N control periods, N+1 state samples at the control times."""

    t: np.ndarray              # (N+1,)
    x: np.ndarray              # (N+1, 10) true plant state
    u: np.ndarray              # (N, 3) command (saturated)
    u_applied: np.ndarray      # (N, 3) after the motor lag
    saturated: np.ndarray      # (N, 3) bool, |u_i| hit U_i^max
    tilt_limited: np.ndarray   # (N,) bool, the tilt limit was active
    correction: np.ndarray     # (N, 3) u - u_ff
    x_ref: np.ndarray          # (N+1, 10) reference state at the control times
    feasible: np.ndarray       # (N,) bool, rotor speeds real and within U_max

    @property
    def position_error(self) -> np.ndarray:
        """Horizontal position error norm (N+1,) [m]."""
        return np.hypot(self.x[:, 0] - self.x_ref[:, 0], self.x[:, 1] - self.x_ref[:, 1])

    @property
    def rms_position_error(self) -> float:
        return float(np.sqrt(np.mean(self.position_error ** 2)))

    @property
    def any_saturation(self) -> bool:
        return bool(self.saturated.any() or self.tilt_limited.any())


class PlantSimulator:
    """6-DoF plant (36) + tracker, stepped one control period at a time (the ROS node's loop).

    ``step()`` measures the state (with optional odometry noise), runs the tracker, applies the
    motor lag, then integrates RK4 over the control period with the integration step of
    ``params.integration_step_s`` (wind/gust forces added to the translational rows).
    """

    def __init__(self, x0, params: Optional[VehicleParams] = None, tracker: Optional[CascadedPidTracker] = None,
                 disturbances: Optional[Disturbances] = None, t0: float = 0.0, backend: str = 'auto',
                 max_steps: int = 0) -> None:
        self.params = params or (tracker.params if tracker is not None else VehicleParams())
        self.model = SixDofModel(self.params)
        self.tracker = tracker
        self.dist = disturbances or Disturbances()
        self.backend = resolve_backend(self.model, backend)
        period = tracker.period if tracker is not None else self.params.integration_step_s
        h = self.params.integration_step_s
        n_sub = int(round(period / h))
        if n_sub < 1 or abs(n_sub * h - period) > 1e-9 * period:
            raise ValueError(f'tracker period {period} s is not a multiple of the integration step {h} s')
        self.period = period
        self.h = h
        self.n_sub = n_sub
        x0 = np.asarray(x0, dtype=np.float64).reshape(-1)
        if x0.shape != (10,) or not np.all(np.isfinite(x0)):
            raise ValueError(f'plant x0: expected 10 finite values (state (33)), got shape {x0.shape}')
        self.x = x0.copy()
        self.t0 = float(t0)
        self.k = 0                       # control periods done; t = t0 + k * period (no drift)
        self.rng = np.random.default_rng(self.dist.seed)
        self._gust = np.zeros(2)
        self._u_applied = np.zeros(3)
        self._dvec = np.zeros(10)
        self._xn = np.empty(10)
        self._ubuf = np.zeros(3)
        self._lag = 0.0 if self.dist.motor_tau_s <= 0 else 1.0 - math.exp(-period / self.dist.motor_tau_s)
        self._stds = np.array([self.dist.odom_pos_std_m] * 2 + [self.dist.odom_vel_std_mps] * 2
                              + [self.dist.odom_att_std_rad] * 3 + [self.dist.odom_rate_std_radps] * 3)
        self._log_t = [self.t0]
        self._log_x = [self.x.copy()]
        self._log_u, self._log_ua, self._log_sat, self._log_tilt, self._log_corr = [], [], [], [], []
        self.last_output: Optional[ControlOutput] = None

    @property
    def t(self) -> float:
        return self.t0 + self.k * self.period

    def measure(self) -> np.ndarray:
        """Odometry: the true state plus the configured noise."""
        if self.dist.has_noise:
            return self.x + self._stds * self.rng.standard_normal(10)
        return self.x.copy()

    def _disturbance_accel(self) -> None:
        d = self.dist
        m = self.params.mass
        if d.gust_std_n > 0:
            a = math.exp(-self.period / d.gust_tau_s)
            self._gust = a * self._gust + d.gust_std_n * math.sqrt(1.0 - a * a) * self.rng.standard_normal(2)
        self._dvec[2] = (d.wind_force_n[0] + self._gust[0]) / m
        self._dvec[3] = (d.wind_force_n[1] + self._gust[1]) / m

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
        ua = self._u_applied
        if self._lag > 0.0:
            for i in range(3):
                ua[i] += self._lag * (out.u[i] - ua[i])
        else:
            ua[0], ua[1], ua[2] = out.u
        if self.dist.active:
            self._disturbance_accel()
        x = self.x
        if self.backend == 'numba':
            for _ in range(self.n_sub):
                _kernels.rk4_step(1, x, ua, self.h, self.model.p, self._dvec, self._xn)
                x, self._xn = self._xn, x
        else:
            for _ in range(self.n_sub):
                xd_extra = self._dvec
                model = self.model
                k1 = model.f(x, ua) + xd_extra
                k2 = model.f(x + 0.5 * self.h * k1, ua) + xd_extra
                k3 = model.f(x + 0.5 * self.h * k2, ua) + xd_extra
                k4 = model.f(x + self.h * k3, ua) + xd_extra
                x = x + (self.h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        self.x = x
        self.k += 1
        self._log_t.append(self.t)
        self._log_x.append(x.copy())
        self._log_u.append(out.u)
        self._log_ua.append(tuple(ua))
        self._log_sat.append(out.saturated)
        self._log_tilt.append(out.tilt_limited)
        self._log_corr.append(out.correction)
        return x.copy()

    def run(self, duration: float) -> 'TrackingLog':
        n = int(round(duration / self.period))
        for _ in range(n):
            self.step()
        return self.log()

    def log(self) -> TrackingLog:
        t = np.array(self._log_t)
        x = np.array(self._log_x)
        u = np.array(self._log_u, dtype=np.float64).reshape(-1, 3)
        ua = np.array(self._log_ua, dtype=np.float64).reshape(-1, 3)
        ref = self.tracker.reference if self.tracker is not None else None
        x_ref = np.array([ref.state6(tt) for tt in t]) if ref is not None else np.full_like(x, np.nan)
        feas = (self.model.control_feasibility(x[:-1], ua).feasible if len(ua)
                else np.zeros(0, dtype=bool))
        return TrackingLog(t=t, x=x, u=u, u_applied=ua,
                           saturated=np.array(self._log_sat, dtype=bool).reshape(-1, 3),
                           tilt_limited=np.array(self._log_tilt, dtype=bool),
                           correction=np.array(self._log_corr, dtype=np.float64).reshape(-1, 3),
                           x_ref=x_ref, feasible=feas)


def simulate_tracking(x0, duration: float, reference: Optional[Reference] = None,
                      params: Optional[VehicleParams] = None, gains: Optional[TrackerGains] = None,
                      feedforward: Optional[FeedForward] = None, disturbances: Optional[Disturbances] = None,
                      backend: str = 'auto', yaw_hold: Optional[float] = None) -> TrackingLog:
    """Fly the 6-DoF plant from x0 for ``duration`` s with the cascaded PID tracking ``reference``
    (planned states when ``feedforward`` is given) and return the logs."""
    params = params or VehicleParams()
    tracker = CascadedPidTracker(params, gains, reference, feedforward, yaw_hold=yaw_hold)
    sim = PlantSimulator(x0, params, tracker, disturbances, t0=reference.t_start if reference is not None else 0.0,
                         backend=backend)
    return sim.run(duration)


# ---------------------------------------------------------------------------------------------
# Reference builders (tests, benchmarks, demos)
# ---------------------------------------------------------------------------------------------
def circle_reference(radius: float, speed: float, duration: float, center=(0.0, 0.0), yaw: float = 0.0,
                     params: Optional[VehicleParams] = None, dt: float = 0.01, phase: float = 0.0) -> Reference:
    """Counter-clockwise circle at constant speed with the trim attitude of (36) at fixed yaw."""
    params = params or VehicleParams()
    t = np.arange(int(round(duration / dt)) + 1) * dt
    w = speed / radius
    th = phase + w * t
    pos = np.column_stack([center[0] + radius * np.cos(th), center[1] + radius * np.sin(th)])
    vel = np.column_stack([-speed * np.sin(th), speed * np.cos(th)])
    acc = np.column_stack([-speed * w * np.cos(th), -speed * w * np.sin(th)])
    roll, pitch, _ = trim_attitude(acc, vel, yaw, params)
    att = np.column_stack([roll, pitch, np.full_like(roll, yaw)])
    return Reference(t, pos, vel, acc, att)


def corner_reference(speed: float, leg_before: float, leg_after: float, start=(0.0, 0.0), yaw: float = 0.0,
                     params: Optional[VehicleParams] = None, dt: float = 0.01) -> Reference:
    """Straight leg along +x, then an instantaneous 90-degree left corner onto +y, constant speed.
    The reference attitude is the trim of each leg (a step at the corner)."""
    params = params or VehicleParams()
    t1 = leg_before / speed
    T = t1 + leg_after / speed
    t = np.arange(int(round(T / dt)) + 1) * dt
    before = t <= t1
    pos = np.where(before[:, None], np.column_stack([start[0] + speed * t, np.full_like(t, start[1])]),
                   np.column_stack([np.full_like(t, start[0] + leg_before), start[1] + speed * (t - t1)]))
    vel = np.where(before[:, None], [speed, 0.0], [0.0, speed])
    acc = np.zeros_like(vel)
    roll, pitch, _ = trim_attitude(acc, vel, yaw, params)
    att = np.column_stack([roll, pitch, np.full_like(roll, yaw)])
    return Reference(t, pos, vel, acc, att, attitude_rate=np.zeros((t.shape[0], 3)))
