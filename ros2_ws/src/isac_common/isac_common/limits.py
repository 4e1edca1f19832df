"""Resource limits: what one scenario, file, message or service request may cost.

The sizes that drive memory and time (antennas N: the solver's N x N matrices per user;
users M; targets J; slots P; positions per service request; RK4 steps per slot; the total
horizon) are checked against :class:`Limits` *before* anything is allocated from them, so
an absurd input is refused in microseconds with one line instead of an
``_ArrayMemoryError`` or hours of work. Every limit is a declared parameter of the nodes
that use it (same name as the field; ``declare_limits``), so ``isac param dump NODE``
shows it and ``-p max_antennas:=128`` raises it.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from .errors import InputError

__all__ = ['Limits', 'LimitError', 'DEFAULT_LIMITS', 'DESCRIPTIONS', 'declare_limits', 'limits_from_node']


class LimitError(InputError):
    """A size over a resource limit; the message names the limit and its parameter."""

    def __init__(self, what: str, value: Any, limit_name: str, limit: Any, *, source: str = '') -> None:
        self.limit_name = limit_name
        self.limit = limit
        self.value = value
        super().__init__(f'{what} = {value} is over the limit {limit_name} = {limit} '
                         f'(raise it with the parameter {limit_name})', source=source, field=what)


@dataclass(frozen=True)
class Limits:
    """Upper bounds (inclusive). Defaults: about 5x the paper scenario (N = 12, M = 8, J = 18,
    P = 60, T = 30 s, 50 RK4 steps per slot) and far below what exhausts 1 GiB."""

    max_antennas: int = 64
    max_users: int = 64
    max_targets: int = 256
    max_slots: int = 600
    max_positions_per_request: int = 4096   # slot-integrated requests: P slots x (K + 1) grid points
    max_rk4_steps_per_slot: int = 10_000
    max_horizon_s: float = 3600.0
    max_track_waypoints: int = 10_000         # waypoints of one user's track in a scenario

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0 \
                    or (f.type in ('int', int) and not isinstance(v, int)):
                raise InputError(f'must be a positive finite number, got {v!r}', field=f.name)

    def check(self, name: str, what: str, value: Any, *, source: str = '') -> None:
        """Raise :class:`LimitError` if ``value`` exceeds the limit ``name``."""
        limit = getattr(self, name)
        if value > limit:
            raise LimitError(what, value, name, limit, source=source)

    def check_scenario_sizes(self, *, num_antennas: Any = None, num_users: Any = None,
                             num_targets: Any = None, num_slots: Any = None, horizon_s: Any = None,
                             integration_step_s: Any = None, source: str = '') -> None:
        """Check the sizes of a scenario before its arrays are built; ``None`` (or a value of
        the wrong type, which the caller reports) skips a check."""
        def num(v: Any) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and not (
                isinstance(v, float) and math.isnan(v))
        for name, what, v in (('max_antennas', 'num_antennas', num_antennas),
                              ('max_users', 'users', num_users),
                              ('max_targets', 'targets', num_targets),
                              ('max_slots', 'num_slots', num_slots),
                              ('max_horizon_s', 'horizon_s', horizon_s)):
            if num(v):
                self.check(name, what, v, source=source)
        if num(horizon_s) and num(num_slots) and num(integration_step_s) and num_slots > 0 \
                and integration_step_s > 0 and math.isfinite(horizon_s):
            steps = horizon_s / num_slots / integration_step_s
            if steps > self.max_rk4_steps_per_slot:
                raise LimitError('RK4 steps per slot (horizon_s / num_slots / vehicle.integration_step_s)',
                                 f'{steps:.0f}', 'max_rk4_steps_per_slot', self.max_rk4_steps_per_slot,
                                 source=source)


DEFAULT_LIMITS = Limits()

DESCRIPTIONS = {
    'max_antennas': 'limit: antennas N of a scenario or a scenario override (the solver holds N x N matrices per user)',
    'max_users': 'limit: users M of a scenario',
    'max_targets': 'limit: sensing targets J of a scenario',
    'max_slots': 'limit: slots P of a scenario, a plan or a beamforming schedule',
    'max_positions_per_request': 'limit: positions in one /isac_beamformer/solve request',
    'max_rk4_steps_per_slot': 'limit: RK4 steps per slot (slot duration / vehicle.integration_step_s)',
    'max_horizon_s': 'limit: mission horizon T [s]',
    'max_track_waypoints': 'limit: waypoints of one user track (scenario user_tracks)',
}


def declare_limits(node: Any) -> Limits:
    """Declare every limit as a read-only parameter of ``node`` (defaults: :class:`Limits`)
    and return the limits it was started with. Raises InputError on a non-positive value."""
    from rcl_interfaces.msg import ParameterDescriptor
    for f in dataclasses.fields(Limits):
        default = getattr(DEFAULT_LIMITS, f.name)
        node.declare_parameter(f.name, default, ParameterDescriptor(
            description=f'{DESCRIPTIONS[f.name]} (default {default})', read_only=True,
            dynamic_typing=True))   # -p max_horizon_s:=7200 (an int) is fine; a string is refused below
    return limits_from_node(node)


def limits_from_node(node: Any) -> Limits:
    """The :class:`Limits` of a node's declared limit parameters."""
    values = {}
    for f in dataclasses.fields(Limits):
        v = node.get_parameter(f.name).value
        values[f.name] = float(v) if f.type in ('float', float) and isinstance(v, int) and not isinstance(v, bool) else v
    return Limits(**values)
