"""The rescue re-plan's trigger and reachability check without rclpy (docs/ARCHITECTURE.md,
"Receding-horizon replanning", rescue).

Routine receding-horizon windows (:mod:`.replan_session`) replan a few slots from a predicted
state on a fixed schedule; a flight that saturates its rotors or diverges from the plan in force
needs the *remainder* re-planned at once from where the vehicle is.  :class:`RescueTrigger` decides
that from what the plant publishes:

- rotor saturation: a rotor's xi_i^2 in the ``/uav/control`` sample on the clip bound 0 or
  xi_max^2 (the plant publishes the rotors' speeds clipped to [0, xi_max^2], the clamp of its
  saturated model of (36); the saturation FlightStatus times and the verdict judges); the trigger
  fires when the saturated time inside the last ``window_s`` reaches ``saturation_s`` (a
  persistent saturation, not one gust's period).  The sample's ``saturated`` flag (a torque
  clipped at U_max by the tracker) is not used: under the ``gale`` profile's odometry noise the
  rate loop clips torques 4.5 s of a 10 s flight whose rotors never clamp (quick, P1);
- divergence: the horizontal distance of the measured position from the plan in force at the
  same plan time above ``tracking_error_m``.

After a trigger it is disarmed until the session re-arms it (:meth:`RescueTrigger.disarm`): one
rescue at a time, and a hold-off after it so that the new plan is flown before it is judged.

:func:`unreachable_reason` is the cheap physical bound on the remainder problem: the goal p_F
cannot be reached from a state at tau_f when it is farther than V_max (38b) times the time left
(plus the terminal tolerance of (38e)) -- no solve can change that, so the rescue says so instead
of trying.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Optional, Sequence

import numpy as np

__all__ = ['RescueSettings', 'RescueTrigger', 'PlanPath', 'control_saturated', 'unreachable_reason']


def _param(default: Any, text: str) -> Any:
    return field(default=default, metadata={'doc': text})


@dataclass(frozen=True)
class RescueSettings:
    """The planner's ``rescue_*`` parameters (read-only); one home for their names, defaults and
    descriptions (the node declares :meth:`parameters`).  Defaults measured on the plant flying the
    quick scenario's initial P1 / P2 trajectory (:mod:`isac_planner.initial`; tests/test_rescue.py
    flies the same): the largest tracking error in calm air 0.40 / 0.00 m, under ``gale`` (seed
    0) 0.72 / 0.52 m, under ``storm`` 1.10 / 0.68 m, no rotor clamped; a 50 N wind ([40, -30] N)
    leaves the plan 10-12 m behind (3 m crossed at 0.9-1.1 s) and with 6 N gusts on it the P2
    flight clamps a rotor 8.6 s of 10 (0.25 s of the last 0.5 s reached at 1.69 s) and ends 130 m
    off.  3 m is 2.7 x the storm's worst and 3 x the verdict's 1 m flight tolerance."""

    mode: str = _param('auto', 'rescue re-plan of the remainder on a saturating or diverging flight (with replan '
                               'receding): on, off, or auto (P1 only: a P2 rescue from a displaced state made the '
                               'flight diverge, docs/ARCHITECTURE.md)')
    tracking_error_m: float = _param(3.0, 'trigger: horizontal distance of the measured position from the plan '
                                          'in force above this [m]')
    saturation_s: float = _param(0.25, 'trigger: a rotor clamped (xi_i^2 at 0 or xi_max^2 on /uav/control) for '
                                       'at least this long within the last rescue_window_s [s]')
    window_s: float = _param(0.5, 'sliding window of the saturation trigger [s]')
    holdoff_slots: int = _param(1, 'after a rescue outcome no new trigger until this many slots after its '
                                   'boundary (the new plan is flown before it is judged)')

    @classmethod
    def parameters(cls) -> list[tuple[str, Any, str]]:
        """(ROS parameter name, default, description) of every field, in field order."""
        return [(f'rescue_{f.name}', f.default, f.metadata['doc']) for f in fields(cls)]

    @classmethod
    def from_params(cls, value: Callable[[str], Any]) -> 'RescueSettings':
        """From a parameter getter, each cast to its default's type; ValueError naming a bad one."""
        out = cls(**{f.name: type(f.default)(value(f'rescue_{f.name}')) for f in fields(cls)})
        out.check()
        return out

    def check(self) -> None:
        for name in ('tracking_error_m', 'saturation_s', 'window_s'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'rescue_{name} must be a finite number > 0, got {v!r}')
        if self.saturation_s > self.window_s:
            raise ValueError(f'rescue_saturation_s ({self.saturation_s:g}) must not exceed rescue_window_s '
                             f'({self.window_s:g})')
        if self.holdoff_slots < 0:
            raise ValueError('rescue_holdoff_slots must be >= 0')
        if self.mode not in ('auto', 'on', 'off'):
            raise ValueError(f"rescue_mode must be 'auto', 'on' or 'off', not {self.mode!r}")

    def active(self, scheme: str) -> bool:
        """Whether a flight of ``scheme`` is rescued: 'auto' rescues the schemes whose spec says so
        (:class:`isac_planner.schemes.ReplanSupport` ``auto_rescue``: P1; not P2)."""
        if self.mode != 'auto':
            return self.mode == 'on'
        from . import schemes
        replan = schemes.get(scheme).replan
        return replan is not None and replan.auto_rescue


def control_saturated(rotor_speeds_squared: Sequence[float], xi_max_sq: float, rel_tol: float = 1e-9) -> bool:
    """Whether one ``/uav/control`` sample reports a clamped rotor: a published xi_i^2 on the
    plant's clamp bound 0 or xi_max^2 (the plant clips the published values to that range, so a
    value there is a clamped rotor).  No rotor speeds (an empty or non-finite list): False."""
    s = np.asarray(rotor_speeds_squared, dtype=float).reshape(-1)
    if not s.size or not np.all(np.isfinite(s)):
        return False
    tol = rel_tol * xi_max_sq
    return bool(np.any(s >= xi_max_sq - tol) or np.any(s <= tol))


class PlanPath:
    """The horizontal path of the plan in force over plan time: revision 0's, with every later
    revision spliced in from its first boundary (the plant flies the old plan until then)."""

    def __init__(self, t: np.ndarray, p: np.ndarray) -> None:
        self.t = np.asarray(t, float).copy()
        self.p = np.asarray(p, float)[:, :2].copy()

    def splice(self, t_from: float, t: np.ndarray, p: np.ndarray) -> None:
        """From plan time ``t_from`` on, the path is (t, p) (a revision's rollout)."""
        keep = self.t < t_from - 1e-9
        self.t = np.concatenate([self.t[keep], np.asarray(t, float)])
        self.p = np.vstack([self.p[keep], np.asarray(p, float)[:, :2]])

    def position(self, t: float) -> np.ndarray:
        return np.array([np.interp(t, self.t, self.p[:, 0]), np.interp(t, self.t, self.p[:, 1])])


class RescueTrigger:
    """Decides 'rescue' from a stream of samples (plan time, tracking error, saturated) in
    plan-time order (module docstring).  ``update`` returns the trigger's reason or None."""

    def __init__(self, settings: RescueSettings) -> None:
        self.settings = settings
        self._sat: deque = deque()        # (t_start, t_end) of saturated intervals inside the window
        self._last_t: Optional[float] = None
        self.armed_from = -math.inf       # plan time from which it may fire
        self.fired = 0

    def saturated_time(self, t: float) -> float:
        """Saturated time within (t - window_s, t] [s]."""
        lo = t - self.settings.window_s
        return float(sum(max(0.0, b - max(a, lo)) for a, b in self._sat))

    def update(self, t: float, tracking_error_m: float, saturated: bool) -> Optional[str]:
        """One sample: the interval since the previous sample counts as saturated when this
        sample is (its control is the one of the period that ended at ``t``)."""
        cfg = self.settings
        if self._last_t is not None and t <= self._last_t:
            return None
        if saturated and self._last_t is not None:
            self._sat.append((self._last_t, t))
        self._last_t = t
        while self._sat and self._sat[0][1] <= t - cfg.window_s:
            self._sat.popleft()
        if t < self.armed_from:
            return None
        why = []
        sat = self.saturated_time(t)
        if sat >= cfg.saturation_s - 1e-9:
            why.append(f'rotors saturated {sat:.3f} s of the last {cfg.window_s:g} s '
                       f'(>= rescue_saturation_s {cfg.saturation_s:g})')
        if math.isfinite(tracking_error_m) and tracking_error_m > cfg.tracking_error_m:
            why.append(f'tracking error {tracking_error_m:.2f} m (> rescue_tracking_error_m '
                       f'{cfg.tracking_error_m:g})')
        if not why:
            return None
        self.fired += 1
        self.armed_from = math.inf        # one rescue at a time: the session re-arms it
        return ', '.join(why)

    def disarm(self, until_t: float) -> None:
        """No trigger before plan time ``until_t`` (``math.inf``: until re-armed)."""
        self.armed_from = float(until_t)


def unreachable_reason(p: np.ndarray, goal: np.ndarray, t_left_s: float, v_max: float,
                       terminal_tol_m: float) -> str:
    """Why p_F cannot be reached from position ``p`` in ``t_left_s`` at a speed of at most
    ``v_max`` (38b) within ``terminal_tol_m`` (38e), or '' when the bound allows it."""
    d = float(np.hypot(*(np.asarray(goal, float)[:2] - np.asarray(p, float)[:2])))
    reach = v_max * max(t_left_s, 0.0) + terminal_tol_m
    if d <= reach:
        return ''
    return (f'goal unreachable in the time left: p_F is {d:.1f} m away, {max(t_left_s, 0.0):.2f} s left, '
            f'at V_max {v_max:g} m/s at most {reach:.1f} m')
