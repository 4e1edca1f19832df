"""Disturbance scenarios as data: named profiles of the plant's seeded disturbance model.

The model is `uav_dynamics_sim.disturbances.Disturbances` (constant wind + Ornstein-Uhlenbeck
gusts on the translational rows of (36), white odometry noise, first-order motor lag); the
plant node takes its fields as ROS parameters. A profile fixes all of them (a key it omits
takes the model's default, i.e. off); the seed stays a separate mission option, so one
(profile, seed) pair is one reproducible flight. The shipped profiles are in
``config/disturbances.yaml``; ``resolve`` also takes a YAML file holding one profile.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Optional

from isac_common.errors import InputError
from isac_common.files import read_mapping

PROFILES_FILE = 'disturbances.yaml'
# Disturbances fields the plant node exposes as parameters (the model's attitude/rate
# odometry noise is not a plant parameter, so a profile cannot set it).
PLANT_KEYS = ('wind_force_n', 'gust_std_n', 'gust_tau_s', 'odom_pos_std_m', 'odom_vel_std_mps', 'motor_tau_s')


class DisturbanceError(InputError):
    """A profile that does not exist or does not fit the disturbance model (one line)."""


@dataclass(frozen=True)
class DisturbanceProfile:
    name: str
    description: str
    values: dict[str, Any]   # every PLANT_KEYS entry, validated by the model

    def plant_params(self) -> dict[str, Any]:
        """The plant node's ROS parameters for this profile (the seed is set separately)."""
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in self.values.items()}

    def model(self, seed: int = 0) -> Any:
        """The plant's `Disturbances` for this profile and ``seed``."""
        from uav_dynamics_sim.disturbances import Disturbances
        return Disturbances(**self.values, seed=int(seed))

    def to_dict(self) -> dict[str, Any]:
        return {'name': self.name, 'description': self.description, **self.plant_params()}


def profiles_path() -> Path:
    from isac_bringup.paths import config_dir
    return config_dir() / PROFILES_FILE


def _profile(name: str, body: Any, source: str) -> DisturbanceProfile:
    from uav_dynamics_sim.disturbances import Disturbances
    if body is None:
        body = {}
    if not isinstance(body, Mapping):
        raise DisturbanceError(f'{source}: profile {name!r} must be a mapping of disturbance parameters')
    body = dict(body)
    description = body.pop('description', '')
    if not isinstance(description, str):
        raise DisturbanceError(f'{source}: profile {name!r}: description must be a string')
    unknown = sorted(set(body) - set(PLANT_KEYS))
    if unknown:
        raise DisturbanceError(f'{source}: profile {name!r}: unknown key {unknown[0]!r} '
                               f'(known: description, {", ".join(PLANT_KEYS)})')
    try:
        model = Disturbances(**body)   # the model's own validation (finite, >= 0, tau > 0)
    except (ValueError, TypeError) as exc:
        raise DisturbanceError(f'{source}: profile {name!r}: {exc}')
    values = {k: getattr(model, k) for k in PLANT_KEYS}
    values['wind_force_n'] = [float(v) for v in values['wind_force_n']]
    return DisturbanceProfile(name=name, description=description, values=values)


def load_profiles(path: Optional[Path] = None) -> dict[str, DisturbanceProfile]:
    """All profiles of a profiles file (``profiles: {name: {...}}``), validated."""
    path = Path(path) if path is not None else profiles_path()
    try:
        doc = read_mapping(path, what='disturbance profiles file')
    except InputError as exc:
        raise DisturbanceError(str(exc)) from None
    if not isinstance(doc.get('profiles'), Mapping) or set(doc) != {'profiles'}:
        raise DisturbanceError(f'disturbance profiles {path}: expected `profiles: {{name: {{...}}}}`')
    return {str(n): _profile(str(n), b, str(path)) for n, b in doc['profiles'].items()}


def resolve(spec: str) -> DisturbanceProfile:
    """A shipped profile by name, or a YAML file holding one profile (its keys at the top
    level, optional ``name`` and ``description``)."""
    shipped = load_profiles()
    if spec in shipped:
        return shipped[spec]
    path = Path(spec)
    if spec.endswith(('.yaml', '.yml', '.json')) or path.is_file():
        try:
            body = dict(read_mapping(path, what='disturbance profile', allow_empty=True))
        except InputError as exc:
            raise DisturbanceError(str(exc)) from None
        name = body.pop('name', path.stem)
        if not isinstance(name, str) or not name:
            raise DisturbanceError(f'disturbance profile {spec}: name must be a non-empty string')
        return _profile(name, body, spec)
    raise DisturbanceError(f'unknown disturbance profile {spec!r} (profiles: {", ".join(shipped)}; '
                           'or a YAML file of one profile)')
