"""Cascaded PID controller of the plant (paper Fig. 7), as RotorPy keeps the controller apart from
vehicle, trajectory and wind.

* outer loop: position/velocity PID -> desired horizontal acceleration (+ reference acceleration
  feed-forward);
* inversion of the translational rows of (36) at the current yaw and velocity
  (``_equations.eq6_trim_attitude``, the one inversion: also :func:`trim_attitude`) -> desired roll
  zeta, pitch eta; the total tilt is limited (|b| = g tan(tilt) exactly) by the gains' ``max_tilt_rad``
  and by the rotors: holding the lift m g / cos(tilt) needs cos(tilt) >= 1 / (thrust_margin *
  max_thrust_to_weight), the margin left for the attitude torques;
* attitude loop: PID on roll/pitch giving angular accelerations, mapped to u1, u2 through
  I_xx/(l K_p), I_yy/(l K_p) with the known Coriolis/gyroscopic/friction torques of (36)
  compensated; yaw hold through u3 = I_zz alpha/K_m (+ compensation);
* saturation |u_i| <= U_i^max (38a), clamping anti-windup on every integrator;
* a switch to a plan revision's reference (:meth:`CascadedPidTracker.switch_reference`) is
  bumpless: the position integrator takes up the jump of the outer loop's command.

With a 6-DoF control profile (feed-forward and planned states, :mod:`.reference`), the controller
applies u_ff(t) and the PID only corrects the error against the planned state: at an exact replay
the correction is exactly zero.  Plain Python (no rclpy).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Any, Mapping, Optional, Sequence, Tuple

import numpy as np

from . import _equations as eq
from . import _kernels
from .reference import FeedForward, Reference
from isac_common.vehicle import VehicleParams, dataclass_from_mapping

__all__ = ['TrackerGains', 'ControlOutput', 'CascadedPidTracker', 'CommandFilter', 'trim_attitude']

_TWO_PI = 2.0 * math.pi


def _wrap(a: float) -> float:
    """Angle to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


@dataclass(frozen=True)
class TrackerGains:
    """Gains and limits of the cascaded PID (SI units; angles in rad).

    Defaults: outer PID poles at a triple s = -1.5 rad/s ((s + 1.5)^3: no slow integrator mode),
    attitude loop 12 rad/s critically damped (behind a 10 rad/s command filter on 3-DoF / waypoint
    references), yaw ~3 rad/s (K_m U3max/I_zz is only ~2.3 rad/s^2, so yaw is slow by design).
    Measured (docs/STUDIES.md, gale at -25 dBm, 10 seeds open loop): with the old defaults
    (poles at 1.2, integrator cap 3 m/s^2, no filter) P1 tumbled behind the gale's 50 ms motor
    lag (final error 13-431 m) and P2 tracked to 0.57 m RMS; the cap must exceed the gale's wind
    (15 N on 3 kg = 5 m/s^2) or the P term carries the rest as a standing error.  The attitude
    loop at 15 rad/s (225 / 30) kept ~23 deg of phase margin behind the 50 ms lag: P2's
    feed-forward flights swung +-30-50 deg at 100-250 deg/s late in the flight and one of 40 gale
    seeds tumbled (53.6 m); at 12 rad/s none of 40 seeds ends more than 0.57 m off (P1: 0.62 m).
    """

    kp_pos: float = 6.75          # [1/s^2]  3 a^2, a = 1.5 rad/s
    kd_pos: float = 4.5           # [1/s]    3 a, on velocity error
    ki_pos: float = 3.375         # [1/s^3]  a^3
    i_pos_limit: float = 8.0      # max |ki_pos * integral| [m/s^2]
    kp_att: float = 144.0         # [1/s^2]  w^2, w = 12 rad/s
    kd_att: float = 24.0          # [1/s]    2 w
    ki_att: float = 0.0           # [1/s^3] (off: the model terms are compensated)
    i_att_limit: float = 5.0      # max |ki_att * integral| [rad/s^2]
    kp_yaw: float = 9.0
    kd_yaw: float = 6.0
    max_tilt_rad: float = 1.3     # total tilt limit (the rotors' limit via thrust_margin also applies)
    attitude_filter_rad_s: float = 10.0   # command filter of the desired roll/pitch (0: off); see CommandFilter
    thrust_margin: float = 0.9    # fraction of the rotors' maximum lift the tilt limit may use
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
        if not 0.0 < self.thrust_margin <= 1.0:
            raise ValueError(f"tracker gain 'thrust_margin': must be in (0, 1], got {self.thrust_margin!r}")
        if not self.rate_hz > 0:
            raise ValueError(f"tracker gain 'rate_hz': must be > 0, got {self.rate_hz!r}")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'TrackerGains':
        return dataclass_from_mapping(cls, d, 'tracker')

    # The plant node's ROS parameters ``tracker.<field>`` (``rate_hz`` is its ``control_rate_hz``).
    PARAMETER_PREFIX = 'tracker.'

    @classmethod
    def parameters(cls) -> list:
        """(ROS parameter name, default, description) of every gain but ``rate_hz``, in field order."""
        return [(cls.PARAMETER_PREFIX + f.name, float(f.default),
                 f'tracker gain {f.name} (uav_dynamics_sim.controller.TrackerGains; SI units, angles in rad)')
                for f in fields(cls) if f.name != 'rate_hz']

    @classmethod
    def from_params(cls, value, rate_hz: float) -> 'TrackerGains':
        """From a parameter getter (``value('tracker.kp_pos')`` ...) and the control rate."""
        n = len(cls.PARAMETER_PREFIX)
        return cls(rate_hz=rate_hz, **{name[n:]: value(name) for name, _, _ in cls.parameters()})

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}



def trim_attitude(acc_xy, vel_xy, yaw, params: VehicleParams, max_tilt: Optional[float] = None):
    """Roll zeta and pitch eta that give the horizontal acceleration ``acc_xy`` at velocity
    ``vel_xy`` and yaw ``yaw`` (``_equations.eq6_trim_attitude``, vectorised).

    Returns (roll, pitch, limited) where ``limited`` marks samples whose demanded tilt exceeded
    ``max_tilt`` and was scaled back (direction kept).
    """
    acc_xy = np.asarray(acc_xy, dtype=np.float64)
    vel_xy = np.asarray(vel_xy, dtype=np.float64)
    bmax = np.inf if max_tilt is None else params.g * math.tan(max_tilt)
    roll, pitch, limited = eq.eq6_trim_attitude(acc_xy[..., 0], acc_xy[..., 1], vel_xy[..., 0], vel_xy[..., 1],
                                                np.asarray(yaw, dtype=np.float64), bmax, eq.param_vector(params))
    return roll, pitch, np.asarray(limited, dtype=bool)


class CommandFilter:
    """Critically damped second-order command filter theta'' = w^2 (u - theta) - 2 w theta' of one
    angle, advanced exactly over each control period with the command u held; gives the desired
    angle, rate and angular acceleration as one consistent signal.

    Why: the 3-DoF model (35) takes the attitude as its control, held per slot, so the attitude it
    asks for steps at slot boundaries (up to chi_max).  Unfiltered, the attitude loop answers a
    step with a torque far beyond U_max; the rotors saturate, and behind a motor lag the loop is
    driven unstable.  The filter asks only for what the loop can fly; the position loop takes up
    the lag (about 2 / w) it adds."""

    def __init__(self, bandwidth: float) -> None:
        self.w = float(bandwidth)
        self.theta: Optional[float] = None
        self.rate = 0.0
        self._m: dict = {}

    def reset(self) -> None:
        self.theta, self.rate = None, 0.0

    def _transition(self, h: float) -> Tuple[float, float, float, float]:
        m = self._m.get(h)
        if m is None:   # exp(A h), A = [[0, 1], [-w^2, -2 w]] (double pole at -w)
            w = self.w
            e = math.exp(-w * h)
            m = self._m[h] = ((1.0 + w * h) * e, h * e, -w * w * h * e, (1.0 - w * h) * e)
        return m

    def update(self, u: float, h: float) -> Tuple[float, float, float]:
        """(theta, theta', theta'') at the start of a period of length h with command u, then
        advance the state to its end."""
        if self.theta is None:
            self.theta = u
        th, rt = self.theta, self.rate
        acc = self.w * self.w * (u - th) - 2.0 * self.w * rt
        m = self._transition(h)
        d = th - u
        self.theta, self.rate = u + m[0] * d + m[1] * rt, m[2] * d + m[3] * rt
        return th, rt, acc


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
        self.max_tilt = self.tilt_limit(self.params, self.gains)
        self._bmax = self.params.g * math.tan(self.max_tilt)
        self._trim: Optional[Reference] = None
        self._bump_from: Optional[Reference] = None
        w = self.gains.attitude_filter_rad_s
        self._filters = (CommandFilter(w), CommandFilter(w)) if w > 0.0 else None
        self.reset()

    @staticmethod
    def tilt_limit(params: VehicleParams, gains: TrackerGains) -> float:
        """Total tilt the controller may demand: ``max_tilt_rad``, and the rotors' lift limit
        cos(tilt) >= 1 / (thrust_margin * max_thrust_to_weight) (the lift m g / cos(tilt) of (20)
        within that fraction of 4 K_p xi_max^2)."""
        r = gains.thrust_margin * params.max_thrust_to_weight
        rotor = math.acos(1.0 / r) if r > 1.0 else 0.0
        return min(gains.max_tilt_rad, rotor) if rotor > 0.0 else gains.max_tilt_rad

    def reference_state(self, t: float, yaw: Optional[float] = None) -> np.ndarray:
        """6-DoF state (33) of the reference at t; for a reference without attitude (P0/P1 plans)
        the attitude trimmed for its acceleration at the held yaw (default: ``yaw_hold`` or 0),
        with the trim's rates: the state a flight of that plan starts from."""
        ref = self.reference
        if ref is None:
            raise RuntimeError('tracker: no reference set')
        if ref.has_attitude:
            return ref.state6(t)
        if self.yaw_hold is None:
            self.yaw_hold = 0.0 if yaw is None else float(yaw)
        if self._trim is None:
            self._trim = self._trim_reference(self.yaw_hold)
        return self._trim.state6(t)

    def reset(self) -> None:
        self._ipos = [0.0, 0.0]
        self._iatt = [0.0, 0.0]
        self._lam = 0.0
        if self._filters is not None:
            for f in self._filters:
                f.reset()

    def set_reference(self, reference: Reference, feedforward: Optional[FeedForward] = None) -> None:
        if feedforward is not None and not reference.has_attitude:
            raise ValueError('tracker: feed-forward needs the planned 6-DoF states as reference')
        self.reference = reference
        self.feedforward = feedforward
        self._trim = None
        self.reset()

    def switch_reference(self, reference: Reference, feedforward: Optional[FeedForward] = None,
                         bumpless: bool = True) -> None:
        """Fly ``reference`` (and ``feedforward``) from now on, integrators kept -- a plan revision
        adopted at a slot boundary.  ``bumpless``: at the next :meth:`compute` (its measured state)
        the position integrator takes up the jump of the outer loop's acceleration command
        (reference acceleration + P + D) from the old reference to the new one, within its cap.  A
        revision starts at the state predicted for the vehicle, so its P and D terms drop to about
        zero at the switch: without this the share of a steady disturbance they carried (wind beyond
        ``i_pos_limit``) is lost, and when the revision's feed-forward counters the wind itself the
        integrator's share is counted twice until it unwinds."""
        if feedforward is not None and not reference.has_attitude:
            raise ValueError('tracker: feed-forward needs the planned 6-DoF states as reference')
        self._bump_from = self.reference if bumpless else None
        self.reference, self.feedforward, self._trim = reference, feedforward, None

    def _take_up_bump(self, t: float, r: Sequence[float], X: float, Y: float, vx: float, vy: float) -> None:
        """The bumpless part of :meth:`switch_reference` at the first period of the new reference."""
        g_, old = self.gains, self._bump_from
        self._bump_from = None
        if old is None or g_.ki_pos <= 0.0:
            return
        ro = old.sample(t)
        lim = g_.i_pos_limit / g_.ki_pos
        for i, (p, v) in enumerate(((X, vx), (Y, vy))):
            jump = (ro[4 + i] + g_.kp_pos * (ro[i] - p) + g_.kd_pos * (ro[2 + i] - v)
                    - r[4 + i] - g_.kp_pos * (r[i] - p) - g_.kd_pos * (r[2 + i] - v))
            self._ipos[i] = min(max(self._ipos[i] + jump / g_.ki_pos, -lim), lim)

    def _trim_reference(self, yaw: float) -> Reference:
        """Attitude feed-forward for references without attitude: trim roll/pitch of (36) along the
        reference at the held yaw, differentiated for the desired rates."""
        ref = self.reference
        roll, pitch, _ = trim_attitude(ref.acceleration, ref.velocity, yaw, self.params, self.max_tilt)
        att = np.column_stack([roll, pitch, np.full_like(roll, yaw)])
        return Reference(ref.t, ref.position, ref.velocity, ref.acceleration, att)

    def _invert(self, ax: float, ay: float, vx: float, vy: float, yaw: float):
        """Scalar call of the one inversion ``_equations.eq6_trim_attitude`` (compiled if possible)."""
        if _kernels.AVAILABLE:
            return _kernels.trim_scalar(ax, ay, vx, vy, yaw, self._bmax, self._p)
        r, p, lim = eq.eq6_trim_attitude(ax, ay, vx, vy, yaw, self._bmax, self._p)
        return float(r), float(p), bool(lim)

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
        if self._bump_from is not None:
            self._take_up_bump(t, r, X, Y, vx, vy)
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
        filtered = self._filters is not None and not ff
        # the command filter delays by 2 / w at low frequency: ask for the plan's acceleration that
        # much ahead, so that the filtered attitude arrives when the plan needs it
        acc = self.reference.sample(t + 2.0 / g_.attitude_filter_rad_s)[4:6] if filtered else r[4:6]
        roll_c, pitch_c, limited = self._invert(acc[0] + dax, acc[1] + day, vx, vy, yaw)
        if ff:
            # Difference form: zero acceleration correction gives exactly the planned attitude.
            roll0, pitch0, _ = self._invert(r[4], r[5], vx, vy, yaw)
            roll_d = att_ref[0] + (roll_c - roll0)
            pitch_d = att_ref[1] + (pitch_c - pitch0)
        elif filtered:
            # 3-DoF / waypoint references: fly the filtered command (CommandFilter's why)
            (roll_d, rr, ar), (pitch_d, rp, ap) = (self._filters[0].update(roll_c, dt),
                                                   self._filters[1].update(pitch_c, dt))
            rate_ref = (rr, rp, rate_ref[2])
            angacc_ref = (ar, ap, angacc_ref[2])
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
