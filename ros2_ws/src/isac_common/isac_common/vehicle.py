"""Quad-rotor vehicle parameters (paper Table II) with strict validation.

Plain Python (no rclpy).  ``VehicleParams`` is frozen so that a model built from it can cache
derived constants safely.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Tuple, Union

__all__ = ['VehicleParams', 'dataclass_from_mapping']

# Fields that must be strictly positive (physical constants of Table II and the integrator step).
_POSITIVE = ('mass', 'g', 'arm_length', 'k_p', 'k_m', 'i_xx', 'i_yy', 'i_zz', 'integration_step_s',
             'max_thrust_to_weight')
# Fields that may be zero (a drag-free or gyro-free vehicle is a valid idealisation) but not negative.
_NON_NEGATIVE = ('k_d', 'k_dx', 'k_dy', 'k_dz', 'k_dmx', 'k_dmy', 'k_dmz', 'i_m', 'min_rotor_speed_squared')

# The plant flies the 6-DoF vehicle (33)-(36) whatever the plan's model: this is the id of that
# model (uav_dynamics_sim.models.SixDofModel, registered in uav_dynamics_sim.vehicle_models), the
# model of the plant's ControlInput messages.
PLANT_MODEL = '6dof'


@dataclass(frozen=True)
class VehicleParams:
    """Vehicle constants of the 3-DoF model (13) and the 6-DoF model (21)/(36); defaults = Table II.

    Units: SI; rotor speeds in rad/s, so ``u_max`` (bound (38a)/(41) on u1, u2, u3 of (34)) is in
    rad^2/s^2.  ``chi_max`` bounds the 3-DoF attack angle chi of (13).  ``integration_step_s`` is the
    fixed RK4 step shared by planner and plant.
    """

    mass: float = 3.0            # m_a [kg]
    g: float = 9.8               # [m/s^2]
    arm_length: float = 0.3      # l [m]
    k_p: float = 4.848e-5        # lift coefficient K_p [N/(rad/s)^2]
    k_m: float = 8.891e-7        # yaw-torque coefficient K_m [N m/(rad/s)^2]
    k_d: float = 0.11            # 3-DoF drag K_d [N/(m/s)^2]
    k_dx: float = 0.11           # 6-DoF drag K_dx [N/(m/s)^2]
    k_dy: float = 0.11
    k_dz: float = 0.2            # unused in horizontal flight, kept for completeness
    k_dmx: float = 1.6e-2        # aerodynamic friction torque K_dmx [N m/(rad/s)^2], eq. (19)
    k_dmy: float = 1.6e-2
    k_dmz: float = 0.1
    i_m: float = 8.02e-4         # rotor inertia I_m [kg m^2], eq. (18)
    i_xx: float = 4.29e-2        # [kg m^2]
    i_yy: float = 4.29e-2
    i_zz: float = 7.703e-2
    u_max: Tuple[float, float, float] = (1e5, 1e5, 2e5)   # U_i^max [rad^2/s^2]
    chi_max: float = math.pi / 4                          # [rad]
    integration_step_s: float = 0.01                      # [s]
    # Rotor envelope (not in Table II): xi_min^2 <= xi_i^2 <= xi_max^2 for each rotor with
    # xi_max^2 = max_thrust_to_weight * m g / (4 K_p); motors cannot pull, so xi_min^2 >= 0.
    max_thrust_to_weight: float = 2.0                     # total lift at xi_max over m g [-]
    min_rotor_speed_squared: float = 0.0                  # xi_min^2 [rad^2/s^2]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            name = f.name
            value = getattr(self, name)
            if name == 'u_max':
                value = _as_triple(name, value)
                object.__setattr__(self, name, value)
                continue
            value = _as_float(name, value)
            object.__setattr__(self, name, value)
            if name in _POSITIVE and not value > 0.0:
                raise ValueError(f'vehicle field {name!r}: must be > 0, got {value!r}')
            if name in _NON_NEGATIVE and not value >= 0.0:
                raise ValueError(f'vehicle field {name!r}: must be >= 0, got {value!r}')
        if not 0.0 < self.chi_max < math.pi / 2:
            raise ValueError(f'vehicle field \'chi_max\': must be in (0, pi/2), got {self.chi_max!r}')
        if not self.max_thrust_to_weight > 1.0:
            raise ValueError('vehicle field \'max_thrust_to_weight\': must be > 1 (the vehicle must lift '
                             f'itself), got {self.max_thrust_to_weight!r}')
        if not self.min_rotor_speed_squared < self.max_rotor_speed_squared:
            raise ValueError('vehicle field \'min_rotor_speed_squared\': must be below xi_max^2 = '
                             f'{self.max_rotor_speed_squared:.6g}, got {self.min_rotor_speed_squared!r}')

    # Short aliases matching the paper's symbols.
    @property
    def l(self) -> float:  # noqa: E743 - the paper's symbol
        """Arm length l (alias of ``arm_length``)."""
        return self.arm_length

    @property
    def hover_lift_sum(self) -> float:
        """sum_i xi_i^2 at level hover, m g / K_p (eq. 20 with zero roll and pitch) [rad^2/s^2]."""
        return self.mass * self.g / self.k_p

    @property
    def hover_rotor_speed_squared(self) -> float:
        """xi_h^2 = m g / (4 K_p), each rotor's speed squared at level hover [rad^2/s^2]."""
        return self.hover_lift_sum / 4.0

    @property
    def max_rotor_speed_squared(self) -> float:
        """xi_max^2 = max_thrust_to_weight * m g / (4 K_p) [rad^2/s^2]."""
        return self.max_thrust_to_weight * self.hover_rotor_speed_squared

    @classmethod
    def field_names(cls) -> Tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> 'VehicleParams':
        """Build from a mapping; missing keys take Table II defaults.

        Raises ValueError (one line, naming the field) for an unknown key, a wrong type or a bad value.
        """
        return dataclass_from_mapping(cls, d, 'vehicle')

    def to_dict(self) -> dict:
        """Plain, YAML-friendly mapping; ``from_dict(to_dict())`` round-trips exactly."""
        out = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        out['u_max'] = list(self.u_max)
        return out

    @classmethod
    def from_yaml(cls, path: Union[str, Path], key: str | None = None) -> 'VehicleParams':
        """Load from a YAML file (the whole document, or the mapping under ``key``, e.g. 'vehicle')."""
        import yaml

        with open(path, 'r', encoding='utf-8') as fh:
            doc = yaml.safe_load(fh)
        if doc is None:
            doc = {}
        if key is not None:
            if not isinstance(doc, Mapping) or key not in doc:
                raise ValueError(f'vehicle: key {key!r} not found in {path}')
            doc = doc[key] or {}
        return cls.from_dict(doc)


def dataclass_from_mapping(cls: Any, d: Mapping[str, Any], what: str) -> Any:
    """``cls(**d)`` for a dataclass ``cls``; a one-line ValueError starting with ``what`` for a
    non-mapping or an unknown key (the field validation is the dataclass's own)."""
    if not isinstance(d, Mapping):
        raise ValueError(f'{what}: expected a mapping, got {type(d).__name__}')
    known = {f.name for f in dataclasses.fields(cls)}
    for k in d:
        if k not in known:
            raise ValueError(f'{what}: unknown key {k!r} (known: {", ".join(sorted(known))})')
    return cls(**dict(d))


def _as_float(name: str, value: Any) -> float:
    # PyYAML (YAML 1.1) reads 1e5 or 1.0e5 (no exponent sign) as a *string*: accept numeric strings.
    if isinstance(value, str):
        try:
            value = float(value)
        except ValueError:
            raise ValueError(f'vehicle field {name!r}: expected a number, got str {value!r}') from None
    # bool is an int subclass; a YAML 'true' for a mass is a typo, not 1.0.
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ValueError(f'vehicle field {name!r}: expected a number, got {type(value).__name__} {value!r}')
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f'vehicle field {name!r}: must be finite, got {value!r}')
    return value


def _as_triple(name: str, value: Any) -> Tuple[float, float, float]:
    try:
        items = list(value)
    except TypeError:
        raise ValueError(f'vehicle field {name!r}: expected 3 numbers, got {type(value).__name__} {value!r}') from None
    if len(items) != 3:
        raise ValueError(f'vehicle field {name!r}: expected 3 numbers, got {len(items)}')
    out = []
    for v in items:
        v = _as_float(name, v)
        if not v > 0.0:
            raise ValueError(f'vehicle field {name!r}: entries must be > 0, got {v!r}')
        out.append(v)
    return (out[0], out[1], out[2])
