"""Scenario description of the UAV ISAC mission (paper Section IV, Table II).

A scenario is a YAML file; ``load_scenario('paper')`` / ``load_scenario('quick')`` load the
shipped ones in ``isac_common/scenarios/``, any other argument is a path.  The file is read
by the project's one defensive reader (:func:`isac_common.files.read_mapping`: UTF-8, a mapping,
no duplicate keys, no NaN/inf, bounded size); every field is validated; the sizes (antennas,
users, targets, slots, horizon, RK4 steps per slot) are checked against
:class:`isac_common.limits.Limits` before any array is built.  Errors are :class:`ScenarioError`
(an :class:`isac_common.errors.InputError`, a ``ValueError``), one line naming the file and the field.

YAML conventions (physical units, dB where the paper quotes dB):
- ``beta0_db`` (or linear ``beta0``): channel power gain at the reference distance 1 m, eq. (4).
- ``noise_power_dbm`` (or ``noise_power_w``): sigma_m^2.
- ``gain_threshold_dbm`` or ``gain_thresholds_w``: Theta_j^th, a scalar for all targets or a
  per-target list.
- ``vehicle``: a mapping handed to ``isac_common.vehicle.VehicleParams.from_dict``.
- ``user_tracks`` (optional, beyond the paper): one entry per user, ``{waypoints: [[t, x, y], ...]}``
  (times strictly increasing, held constant outside) or ``{velocity: [vx, vy]}`` (from the user's
  position at t = 0); :mod:`isac_common.world` flies them (world profile ``static`` only).
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import InputError
from .files import read_mapping
from .limits import DEFAULT_LIMITS, LimitError, Limits
from .vehicle import VehicleParams
from .units import db_to_linear, dbm_to_w

SCENARIO_DIR = Path(__file__).resolve().parent / 'scenarios'


class ScenarioError(InputError):
    """Invalid scenario; ``field`` names the offending field, ``source`` the file (if any)."""

    def __init__(self, field_name: str, message: str, source: str = '') -> None:
        super().__init__(message, source=source, field=field_name)

    def _line(self) -> str:
        where = f'{self.source}: ' if self.source else ''
        return f'{where}scenario field {self.field!r}: {self.detail}'.replace('\n', ' ')


def _vehicle_from_dict(d: Mapping[str, Any]) -> VehicleParams:
    """Convert the ``vehicle`` mapping to ``VehicleParams`` (Table II defaults for missing keys)."""
    for k in d:
        if not isinstance(k, str):
            raise ScenarioError('vehicle', f'key {k!r} is not a string')
    try:
        return VehicleParams.from_dict(dict(d))
    except (ValueError, TypeError, OverflowError) as exc:
        raise ScenarioError('vehicle', str(exc)) from None


def _vehicle_to_dict(v: VehicleParams) -> dict:
    return dict(v.to_dict())


@dataclass(frozen=True, eq=False)
class Scenario:
    """All parameters of one mission (paper Section II and IV).

    Arrays: ``users`` (M, 2), ``user_weights`` (M,), ``targets`` (J, 2), ``gain_thresholds_w`` (J,),
    ``start``/``goal`` (2,), ``initial_state_3dof`` (4,), ``initial_state_6dof`` (10,).
    ``beta0`` and ``noise_power_w`` are linear.  ``vehicle`` is a ``VehicleParams``.
    """

    name: str
    altitude: float
    num_antennas: int
    p_max_w: float
    beta0: float
    noise_power_w: float
    path_loss_exponent: float
    v_max: float
    users: np.ndarray
    user_weights: np.ndarray
    targets: np.ndarray
    gain_thresholds_w: np.ndarray
    start: np.ndarray
    goal: np.ndarray
    horizon_s: float
    num_slots: int
    vehicle: VehicleParams
    initial_state_3dof: np.ndarray
    initial_state_6dof: np.ndarray
    user_tracks: tuple = ()   # () or one isac_common.world track per user (the scenario's own world)
    source: str = field(default='', compare=False)

    @property
    def num_users(self) -> int:
        return int(self.users.shape[0])

    @property
    def num_targets(self) -> int:
        return int(self.targets.shape[0])

    @property
    def slot_duration_s(self) -> float:
        return self.horizon_s / self.num_slots

    def vehicle_params(self) -> VehicleParams:
        """The vehicle's parameters (Table II unless the scenario overrides them)."""
        return self.vehicle

    def with_threshold(self, theta_w: float | np.ndarray) -> 'Scenario':
        """Copy with Theta_j^th replaced (scalar for all targets, or a (J,) array), in watts."""
        th = np.broadcast_to(np.asarray(theta_w, dtype=float), (self.num_targets,)).copy()
        if not np.all(np.isfinite(th)) or np.any(th < 0):
            raise ScenarioError('gain_thresholds_w', 'must be finite and >= 0')
        th.setflags(write=False)
        return dataclasses.replace(self, gain_thresholds_w=th)

    def replace(self, **changes: Any) -> 'Scenario':
        """Copy with fields changed, re-validated through :func:`scenario_from_dict`."""
        d = self.to_dict()
        for k, v in changes.items():
            if k == 'gain_thresholds_w':
                d.pop('gain_thresholds_w', None)
            d[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return scenario_from_dict(d, source=self.source)

    def to_dict(self) -> dict:
        """Plain-Python mapping that :func:`scenario_from_dict` accepts (linear units)."""
        return {
            'name': self.name, 'altitude': self.altitude, 'num_antennas': self.num_antennas,
            'p_max_w': self.p_max_w, 'beta0': self.beta0, 'noise_power_w': self.noise_power_w,
            'path_loss_exponent': self.path_loss_exponent, 'v_max': self.v_max,
            'users': self.users.tolist(), 'user_weights': self.user_weights.tolist(),
            'targets': self.targets.tolist(), 'gain_thresholds_w': self.gain_thresholds_w.tolist(),
            'start': self.start.tolist(), 'goal': self.goal.tolist(), 'horizon_s': self.horizon_s,
            'num_slots': self.num_slots, 'vehicle': _vehicle_to_dict(self.vehicle),
            'initial_state_3dof': self.initial_state_3dof.tolist(),
            'initial_state_6dof': self.initial_state_6dof.tolist(),
            **({'user_tracks': [t.to_dict() for t in self.user_tracks]} if self.user_tracks else {}),
        }


_ALLOWED = {
    'name', 'altitude', 'num_antennas', 'p_max_w', 'beta0', 'beta0_db', 'noise_power_w',
    'noise_power_dbm', 'path_loss_exponent', 'v_max', 'users', 'user_weights', 'targets',
    'gain_thresholds_w', 'gain_threshold_dbm', 'start', 'goal', 'horizon_s', 'num_slots',
    'vehicle', 'initial_state_3dof', 'initial_state_6dof', 'user_tracks',
}


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool)


def _float(d: Mapping[str, Any], key: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if key not in d:
        raise ScenarioError(key, 'missing')
    v = d[key]
    if not _is_number(v):
        raise ScenarioError(key, f'expected a number, got {type(v).__name__}')
    try:
        v = float(v)
    except OverflowError:
        raise ScenarioError(key, 'must be finite') from None
    if not math.isfinite(v):
        raise ScenarioError(key, 'must be finite')
    if positive and v <= 0:
        raise ScenarioError(key, f'must be > 0, got {v}')
    if nonneg and v < 0:
        raise ScenarioError(key, f'must be >= 0, got {v}')
    return v


def _int(d: Mapping[str, Any], key: str, minimum: int = 1) -> int:
    if key not in d:
        raise ScenarioError(key, 'missing')
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        else:
            raise ScenarioError(key, f'expected an integer, got {type(v).__name__}')
    v = int(v)
    if v < minimum:
        raise ScenarioError(key, f'must be >= {minimum}, got {v}')
    return v


def _array(v: Any, key: str, shape: tuple) -> np.ndarray:
    """Numeric array of ``shape`` (``None`` entries free, but >= 1)."""
    if isinstance(v, (str, bytes, Mapping)) or v is None:
        raise ScenarioError(key, f'expected a numeric list, got {type(v).__name__}')
    try:
        flat = np.asarray(v, dtype=object)
        if flat.size and not all(_is_number(x) for x in flat.ravel()):
            raise ValueError
        a = np.asarray(v, dtype=float)
    except (ValueError, TypeError, OverflowError):
        raise ScenarioError(key, 'expected a numeric list of shape '
                            + 'x'.join('?' if s is None else str(s) for s in shape)) from None
    if a.ndim != len(shape) or any(s is not None and a.shape[i] != s for i, s in enumerate(shape)):
        raise ScenarioError(key, f'expected shape {tuple("?" if s is None else s for s in shape)}, got {a.shape}')
    if a.size == 0 or any(n == 0 for n in a.shape):
        raise ScenarioError(key, 'must not be empty')
    if not np.all(np.isfinite(a)):
        raise ScenarioError(key, 'must be finite')
    a = a.copy()
    a.setflags(write=False)
    return a


def scenario_from_dict(d: Mapping[str, Any], source: str = '', limits: Limits | None = None) -> Scenario:
    """Validate a mapping (YAML content) and build a :class:`Scenario`.

    The sizes are checked against ``limits`` (default :data:`isac_common.limits.DEFAULT_LIMITS`)
    first, so an absurd count costs nothing; a :class:`LimitError` is re-raised as a
    :class:`ScenarioError` naming the field, the limit and its parameter."""
    try:
        return _scenario_from_dict(d, source, DEFAULT_LIMITS if limits is None else limits)
    except ScenarioError as exc:
        raise exc.with_source(source) if source and source != 'message' else exc
    except RecursionError:
        raise ScenarioError('<root>', 'nested too deeply', source) from None


def _sizes_first(d: Mapping[str, Any], limits: Limits) -> None:
    """Limits before allocation: only lengths and scalars are looked at here."""
    def length(key: str) -> Any:
        v = d.get(key)
        return len(v) if isinstance(v, (list, tuple)) else None
    vehicle = d.get('vehicle')
    step = vehicle.get('integration_step_s', VehicleParams.integration_step_s) \
        if isinstance(vehicle, Mapping) else getattr(vehicle, 'integration_step_s', None)
    try:
        limits.check_scenario_sizes(num_antennas=d.get('num_antennas'), num_users=length('users'),
                                    num_targets=length('targets'), num_slots=d.get('num_slots'),
                                    horizon_s=d.get('horizon_s'), integration_step_s=step)
    except LimitError as exc:
        raise ScenarioError(exc.field, exc.detail) from None


def _scenario_from_dict(d: Mapping[str, Any], source: str, limits: Limits) -> Scenario:
    if not isinstance(d, Mapping):
        raise ScenarioError('<root>', f'expected a mapping, got {type(d).__name__}')
    bad_keys = [k for k in d if not isinstance(k, str)]
    if bad_keys:
        raise ScenarioError('<root>', f'key {bad_keys[0]!r} is not a string')
    unknown = sorted(set(d) - _ALLOWED)
    if unknown:
        raise ScenarioError(str(unknown[0]), 'unknown key')
    _sizes_first(d, limits)
    name = d.get('name', Path(source).stem if source else 'custom')
    if not isinstance(name, str) or not name:
        raise ScenarioError('name', 'expected a non-empty string')

    def lin_or_db(lin: str, log: str, db_to_lin) -> float:
        if (lin in d) == (log in d):
            raise ScenarioError(lin, f'give exactly one of {lin!r} / {log!r}')
        if lin in d:
            return _float(d, lin, positive=True)
        return db_to_lin(_float(d, log))

    beta0 = lin_or_db('beta0', 'beta0_db', db_to_linear)
    noise = lin_or_db('noise_power_w', 'noise_power_dbm', dbm_to_w)

    users = _array(d.get('users'), 'users', (None, 2)) if 'users' in d else None
    if users is None:
        raise ScenarioError('users', 'missing')
    m = users.shape[0]
    if 'user_weights' in d:
        wts = _array(d['user_weights'], 'user_weights', (None,))
        if wts.shape[0] != m:
            raise ScenarioError('user_weights', f'{wts.shape[0]} weights for {m} users')
        if np.any(wts < 0) or not np.any(wts > 0):
            raise ScenarioError('user_weights', 'must be >= 0 and not all zero')
    else:
        wts = np.ones(m)
        wts.setflags(write=False)
    if 'targets' not in d:
        raise ScenarioError('targets', 'missing')
    targets = _array(d['targets'], 'targets', (None, 2))
    j = targets.shape[0]

    if ('gain_thresholds_w' in d) == ('gain_threshold_dbm' in d):
        raise ScenarioError('gain_thresholds_w', "give exactly one of 'gain_thresholds_w' / 'gain_threshold_dbm'")
    key = 'gain_thresholds_w' if 'gain_thresholds_w' in d else 'gain_threshold_dbm'
    raw = d[key]
    if isinstance(raw, (list, tuple)) and len(raw) > max(j, 1):
        raise ScenarioError(key, f'{len(raw)} thresholds for {j} targets')
    th = _array([raw] if _is_number(raw) else raw, key, (None,))
    if th.shape[0] == 1:
        th = np.full(j, th[0])
    if th.shape[0] != j:
        raise ScenarioError(key, f'{th.shape[0]} thresholds for {j} targets')
    if key == 'gain_threshold_dbm':
        th = dbm_to_w(th)
    elif np.any(th < 0):
        raise ScenarioError(key, 'must be >= 0')
    th = np.array(th, dtype=float)
    th.setflags(write=False)

    vehicle_raw = d.get('vehicle', {})
    if vehicle_raw is None:
        vehicle_raw = {}
    if isinstance(vehicle_raw, Mapping):
        vehicle = _vehicle_from_dict(vehicle_raw)
    elif hasattr(vehicle_raw, 'to_dict'):
        vehicle = vehicle_raw
    else:
        raise ScenarioError('vehicle', f'expected a mapping, got {type(vehicle_raw).__name__}')

    def vec(key: str, n: int) -> np.ndarray:
        if key not in d:
            raise ScenarioError(key, 'missing')
        return _array(d[key], key, (n,))

    horizon = _float(d, 'horizon_s', positive=True)
    tracks = _user_tracks(d.get('user_tracks'), users, limits) if 'user_tracks' in d else ()
    return Scenario(
        name=name,
        altitude=_float(d, 'altitude', positive=True),
        num_antennas=_int(d, 'num_antennas', 1),
        p_max_w=_float(d, 'p_max_w', positive=True),
        beta0=beta0,
        noise_power_w=noise,
        path_loss_exponent=_float(d, 'path_loss_exponent', positive=True),
        v_max=_float(d, 'v_max', positive=True),
        users=users, user_weights=wts, targets=targets, gain_thresholds_w=th,
        start=vec('start', 2), goal=vec('goal', 2),
        horizon_s=horizon, num_slots=_int(d, 'num_slots', 1),
        vehicle=vehicle,
        initial_state_3dof=vec('initial_state_3dof', 4),
        initial_state_6dof=vec('initial_state_6dof', 10),
        user_tracks=tracks,
        source=source,
    )


def _user_tracks(raw: Any, users: np.ndarray, limits: Limits) -> tuple:
    """One track per user (isac_common.world), sizes checked before any array is built."""
    from .world import track_from_entry
    key = 'user_tracks'
    if not isinstance(raw, (list, tuple)):
        raise ScenarioError(key, f'expected a list of one track per user, got {type(raw).__name__}')
    if len(raw) != users.shape[0]:
        raise ScenarioError(key, f'{len(raw)} tracks for {users.shape[0]} users')
    out = []
    for i, entry in enumerate(raw):
        wp = entry.get('waypoints') if isinstance(entry, Mapping) else None
        if isinstance(wp, (list, tuple)):
            try:
                limits.check('max_track_waypoints', f'{key}[{i}].waypoints', len(wp))
            except LimitError as exc:
                raise ScenarioError(exc.field, exc.detail) from None
        try:
            out.append(track_from_entry(entry, users[i]))
        except ValueError as exc:
            raise ScenarioError(f'{key}[{i}]', str(exc)) from None
    return tuple(out)


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``isac_common/scenarios``."""
    return sorted(p.stem for p in SCENARIO_DIR.glob('*.yaml'))


def load_scenario(name_or_path: str | os.PathLike = 'paper', limits: Limits | None = None) -> Scenario:
    """Load a shipped scenario by name (``paper``, ``quick``) or a YAML file by path.

    Raises :class:`ScenarioError` (one line naming the file and the field) for anything
    wrong: unreadable, not UTF-8, not a mapping, duplicate keys, NaN/inf, wrong types,
    non-positive physical quantities, sizes over ``limits``."""
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ScenarioError('<file>', f'expected a name or a path, got {type(name_or_path).__name__}')
    s = os.fspath(name_or_path)
    if not s or '\0' in s:
        raise ScenarioError('<file>', f'invalid scenario name or path {s!r}')
    path = Path(s)
    if not path.suffix and os.sep not in s and (SCENARIO_DIR / f'{s}.yaml').is_file():
        path = SCENARIO_DIR / f'{s}.yaml'
    try:
        exists = path.exists()
    except OSError:
        exists = False
    if not exists:
        raise ScenarioError('<file>', f'no such scenario file or shipped name: {s!r} '
                            f'(shipped: {", ".join(shipped_scenarios())})')
    try:
        data = read_mapping(path, what='scenario file')
    except InputError as exc:
        raise ScenarioError(exc.field or '<file>', exc.detail, str(path)) from None
    return scenario_from_dict(data, source=str(path), limits=limits)
