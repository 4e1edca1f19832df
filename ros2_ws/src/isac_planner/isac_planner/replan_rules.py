"""The rules of receding-horizon replanning without state (:mod:`.replan_session` runs them): the
planner's ``replan_*`` parameters (:class:`ReplanSettings`), the check of the planner's replan
configuration, which boundary a slot entered asks for, when a replan is too late, why the user set
changed, and the report of one replan (:class:`ReplanReport`)."""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Callable, Optional, Sequence

import numpy as np

from . import schemes


def _param(default: Any, text: str) -> Any:
    return field(default=default, metadata={'doc': text})


@dataclass(frozen=True)
class ReplanSettings:
    """The node's ``replan_*`` parameters (read-only: fixed for the mission); one home for their
    names (``replan_`` + field), defaults and descriptions: the node declares :meth:`parameters`."""

    every_slots: int = _param(1, 'replan every K-th slot boundary')
    horizon_slots: int = _param(10, 'window length H of a replan [slots]')
    min_window_slots: int = _param(3, 'no replan once fewer slots than this remain after the boundary (a short '
                                      'last window ends in a dash the tracker lags behind)')
    prediction: str = _param('tracking', 'state at the next boundary: tracking (the plan in force there plus the '
                                         'present tracking error) or model (the model rolled out from the '
                                         'measurement, no feedback)')
    sqp_maxiter: int = _param(10, 'SLSQP iterations of one replan (one Algorithm 3 solve; polish only if '
                                  'infeasible)')
    deadline_margin_s: float = _param(0.05, 'a replan is published only if the vehicle is at least this long '
                                            '(plan time) before the boundary it is for; else dropped and counted '
                                            'late')
    disturbance: str = _param('auto', 'external force in the window model: estimate (the disturbance '
                                      "observer's force / mass: the window plan and its feed-forward counter "
                                      'the wind), none (the nominal model), auto (estimate for P1, none for P2: '
                                      'a 6-DoF profile carries no external force); the model prediction of the '
                                      'next boundary uses the estimate unless none')
    extra_delay_s: float = _param(0.0, 'TEST PARAMETER: hold a replan before its deadline check until the '
                                       "vehicle's plan time is this many seconds past its measurement (forces "
                                       'late replans whatever the machine speed); 0 in missions')
    delay_attempt: int = _param(0, 'TEST PARAMETER: apply replan_extra_delay_s only to the n-th replan attempt '
                                   '(1-based; 0: to every replan)')

    @classmethod
    def parameters(cls) -> list[tuple[str, Any, str]]:
        """(ROS parameter name, default, description) of every field, in field order."""
        return [(f'replan_{f.name}', f.default, f.metadata['doc']) for f in fields(cls)]

    @classmethod
    def from_params(cls, value: Callable[[str], Any]) -> 'ReplanSettings':
        """From a parameter getter (``value('replan_every_slots')`` ...), each cast to its default's type."""
        return cls(**{f.name: type(f.default)(value(f'replan_{f.name}')) for f in fields(cls)})


def check_planner_config(scheme: str, replan: str, settings: ReplanSettings) -> None:
    """ValueError naming the first parameter of the planner that cannot work."""
    spec = schemes.get(scheme)          # SchemeError (a ValueError): unknown, or its plugin fails to load
    if replan not in ('off', 'receding'):
        raise ValueError(f"replan must be 'off' or 'receding', not {replan!r}")
    if settings.prediction not in ('tracking', 'model'):
        raise ValueError("replan_prediction must be 'tracking' or 'model'")
    if replan == 'receding' and spec.replan is None:
        able = ' or '.join(s.name for s in schemes.specs(strict=False) if s.replan is not None)
        raise ValueError(f'replan receding needs a dynamic scheme ({able}), not {scheme}')
    if settings.disturbance not in ('auto', 'estimate', 'none'):
        raise ValueError("replan_disturbance must be 'auto', 'estimate' or 'none'")
    if replan == 'receding' and settings.disturbance == 'estimate' and spec.replan.estimate_refused:
        able = ' or '.join(s.name for s in schemes.specs(strict=False)
                        if s.replan is not None and not s.replan.estimate_refused)
        raise ValueError(f'replan_disturbance estimate needs {able}: {spec.replan.estimate_refused}')
    for name in ('every_slots', 'horizon_slots', 'sqp_maxiter', 'min_window_slots'):
        if getattr(settings, name) < 1:
            raise ValueError(f'replan_{name} must be >= 1')


def replan_action(slot: int, num_slots: int, settings: ReplanSettings) -> str:
    """What the vehicle's entering slot ``slot`` (boundary tau_slot) asks for: 'replan' (for the
    boundary tau_{slot+1}), 'skip' (not a K-th boundary) or 'stop' (too little mission left)."""
    if num_slots - (slot + 1) < settings.min_window_slots:
        return 'stop'
    return 'replan' if slot % settings.every_slots == 0 else 'skip'


def late_reason(now: float, margin_s: float, first: int, slot_dur: float) -> Optional[str]:
    """Why a replan for boundary tau_first is too late with the vehicle at plan time ``now``, or None."""
    tau = first * slot_dur
    if now + margin_s <= tau:
        return None
    return (f'missed the boundary of slot {first} (t = {tau:.3f} s): vehicle at t = {now:.3f} s, '
            f'margin {margin_s:.3f} s; the plan in force stays')


def users_changed_reason(changed: Sequence[int], present: np.ndarray) -> str:
    """The reason of a remainder re-plan for a changed user set: who left, who rejoined."""
    left = [int(m) for m in changed if not present[m]]
    back = [int(m) for m in changed if present[m]]
    parts = ([f'user(s) {", ".join(map(str, left))} left'] if left else []) + \
            ([f'user(s) {", ".join(map(str, back))} rejoined'] if back else [])
    return 'user set changed: ' + ', '.join(parts)


@dataclass
class ReplanReport:
    """The outcome of one replan (a PlannerStatus of phase 'replanning')."""

    first_slot: int
    latency_s: float
    outcome: str                       # 'adopted', 'late' or 'failed'; rescue also 'triggered', 'infeasible'
    message: str
    revision: int                      # the revision in force after it
    counts: dict
    kind: str = 'window'               # 'window' (routine, phase 'replanning'), 'rescue' (phase 'rescue') or
                                       # 'remainder' (a requested remainder re-plan: users changed; phase 'remainder')
    trigger_slot: int = -1             # rescue / remainder: the slot the vehicle was in at the trigger / request

    @property
    def text(self) -> str:
        if self.kind == 'rescue' and self.outcome == 'triggered':
            return f'rescue triggered in slot {self.trigger_slot}: {self.message}'
        if self.kind == 'remainder' and self.outcome == 'requested':
            return f'remainder re-plan requested in slot {self.trigger_slot}: {self.message}'
        what = {'rescue': 'rescue re-plan', 'remainder': 'remainder re-plan'}.get(self.kind, 'replan')
        return (f'{what} for slot {self.first_slot}: {self.outcome} after {self.latency_s:.3f} s '
                f'({self.message})')
