"""References of the plant's controller: a time-interpolated waypoint reference, the planner's
piecewise-constant 6-DoF feed-forward (39) and the planned trajectory of a control profile
(as RotorPy keeps trajectories apart from controller and vehicle).

Plain Python (no rclpy).
"""
from __future__ import annotations

import bisect
from typing import Optional, Tuple

import numpy as np

from .integrate import rollout
from .models import SixDofModel
from isac_common.vehicle import VehicleParams

__all__ = ['Reference', 'FeedForward', 'plan_from_profile']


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
