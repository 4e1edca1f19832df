"""Vehicle models as plugins: one :class:`VehicleModelSpec` per model id, found through the Python
entry points of group ``isac.vehicle_models`` (docs/ARCHITECTURE.md, "How to add ... a vehicle model").

A model is one module exporting one spec (``three_dof.py`` (13) and ``six_dof.py`` (33)-(36) here;
any installed distribution may declare more) and one entry point ``ID = package.module:SPEC``.
Everything that used to compare model ids by name -- the control-profile validators, the plant's
flight of a plan, the online predictor, the beamformer, the planner's box, initial guess,
acceptance test and receding horizon -- reads the spec instead.

This module lives in ``uav_dynamics_sim`` so that the plant (here), the beamformer and the planner
(above it) share one registry without an upward import.  It is light on purpose (no numpy): listing
the ids reads the distributions' metadata only; a spec's module is imported when first asked for.
"""
from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from typing import Any, Callable, Optional, Sequence

from isac_common import plugins

__all__ = ['GROUP', 'POSITION_VELOCITY', 'ATTITUDE', 'VehicleModelError', 'VehicleModelSpec', 'ids', 'known',
           'check_id', 'get', 'spec_of', 'make_model', 'profile_sizes', 'clear_cache']

GROUP = 'isac.vehicle_models'
# Every model's state starts with the planar position and velocity (the waypoints, the
# speed limit, the hermite reference and the plant's start read these four entries).
POSITION_VELOCITY = ('x', 'y', 'vx', 'vy')
# The attitude (roll, pitch, yaw) [rad] of state (33) and its rates: a model whose state has them
# carries them into the plan's waypoints and the online prediction from odometry.
ATTITUDE = ('roll', 'pitch', 'yaw')
ATTITUDE_RATES = ('roll_rate', 'pitch_rate', 'yaw_rate')


class VehicleModelError(ValueError):
    """An unknown model id, or a model plugin that cannot be loaded (one-line message)."""


@dataclass(frozen=True)
class VehicleModelSpec:
    """One vehicle model of the planner and the plant.

    ``id``: the name in ControlProfile.model and SchemeSpec.model; ``state`` / ``controls``: the
    layouts (names; the state starts with :data:`POSITION_VELOCITY`); ``make(params)``: the model
    object for a ``VehicleParams`` -- ``name`` (= id), ``nx``, ``nu``, ``params``, ``control_lower``
    / ``control_upper`` (inf: an angle the planner boxes itself), ``f(x, u)`` and ``jacobians(x, u)``
    (one implementation, planned with and flown), ``with_external_accel(a)``; subclassing
    :class:`uav_dynamics_sim.models.VehicleModel` gives all of it from the equation tables.

    ``plant_state``: the state is the plant's own (33) and the controls its (34): the plant starts in
    the plan's initial state and flies the controls as feed-forward, the planner bounds the rotor
    speeds (38a-c), scales the controls by its ``six_dof_control_scale`` and may track the tail
    (LQR).  Otherwise the plant tracks the plan's waypoints from the trimmed state with the plan's
    position and velocity.
    ``tilt_control``: the index of the control that is the tilt from the vertical [rad] (3-DoF: chi),
    bounded by the planning envelope's ``chi_hi`` and checked by the acceptance test; None: none.
    ``control_scale(model)``: the controls' scale in the planner's variables (not plant-state models).
    ``invert(model, vel, acc, upper)``: controls (n, nu) realising the accelerations ``acc`` (n, 2)
    at velocities ``vel`` (n, 2), within ``upper`` (nu,): the start of the planner's initial guess
    (plant-state models use the planner's attitude feedback fit instead).
    ``shift(model, controls, da, tilt_hi)``: the controls giving the same acceleration when the
    external acceleration grows by ``-da``, the tilt at most ``tilt_hi`` (None: the model's bound)
    (receding horizon under an estimated wind); None: carried unchanged."""

    id: str
    description: str
    state: tuple[str, ...]
    controls: tuple[str, ...]
    make: Callable[[Any], Any]
    plant_state: bool = False
    tilt_control: Optional[int] = None
    control_scale: Optional[Callable[[Any], Any]] = None
    invert: Optional[Callable[..., Any]] = None
    shift: Optional[Callable[..., Any]] = None

    def __post_init__(self) -> None:
        if tuple(self.state[:4]) != POSITION_VELOCITY:
            raise VehicleModelError(f'vehicle model {self.id!r}: the state must start with {POSITION_VELOCITY}, '
                                    f'not {tuple(self.state[:4])}')
        if not self.controls:
            raise VehicleModelError(f'vehicle model {self.id!r}: no controls')

    @property
    def nx(self) -> int:
        return len(self.state)

    @property
    def nu(self) -> int:
        return len(self.controls)

    def has(self, names: Sequence[str]) -> bool:
        """Whether every one of ``names`` is a state entry."""
        return all(n in self.state for n in names)

    def attitude(self, x: Any) -> Any:
        """(roll, pitch, yaw) (n, 3) of states ``x`` (n, nx); zeros for a model without attitude."""
        import numpy as np
        x = np.asarray(x, dtype=float)
        if not self.has(ATTITUDE):
            return np.zeros((len(x), 3))
        return x[:, [self.state.index(n) for n in ATTITUDE]].copy()

    def state_from_measurement(self, position: Any, velocity: Any, euler: Any = None, euler_rates: Any = None) -> Any:
        """This model's state of a measurement: the planar position and velocity, and (where the
        state has them) the Euler angles and their rates (zero when not measured)."""
        import numpy as np
        known = dict(zip(POSITION_VELOCITY, np.concatenate([np.asarray(position, float).reshape(2),
                                                             np.asarray(velocity, float).reshape(2)])))
        known.update(zip(ATTITUDE, np.zeros(3) if euler is None else np.asarray(euler, float).reshape(3)))
        known.update(zip(ATTITUDE_RATES, np.zeros(3) if euler_rates is None else np.asarray(euler_rates, float).reshape(3)))
        missing = [n for n in self.state if n not in known]
        if missing:
            raise VehicleModelError(f'vehicle model {self.id!r}: state entries {missing} are not measured')
        return np.array([known[n] for n in self.state], dtype=float)


@functools.lru_cache(maxsize=None)
def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return plugins.entry_points(GROUP, 'vehicle model', VehicleModelError)


def ids() -> tuple[str, ...]:
    """The installed vehicle models' ids, sorted (from the metadata only: no plugin is imported)."""
    return tuple(_entry_points())


def known(model_id: str) -> bool:
    """Whether a vehicle model of that id is installed."""
    return model_id in _entry_points()


def check_id(model_id: str) -> str:
    """``model_id`` if a vehicle model of that id is installed, else VehicleModelError (one line;
    the metadata only)."""
    if model_id not in _entry_points():
        raise VehicleModelError(f'unknown vehicle model {model_id!r} (known: {", ".join(ids()) or "none installed"})')
    return model_id


@functools.lru_cache(maxsize=None)
def get(model_id: str) -> VehicleModelSpec:
    """The spec of vehicle model ``model_id`` (its plugin imported once; a failure is not cached)."""
    ep = _entry_points()[check_id(model_id)]
    try:
        spec = ep.load()
    except Exception as exc:
        raise VehicleModelError(f'vehicle model {model_id!r}: its plugin {ep.value} failed to load: '
                                f'{type(exc).__name__}: {exc}'.replace('\n', ' ')) from exc
    if not isinstance(spec, VehicleModelSpec):
        raise VehicleModelError(f'vehicle model {model_id!r}: {ep.value} is a {type(spec).__name__}, '
                                'not a VehicleModelSpec')
    if spec.id != model_id:
        raise VehicleModelError(f'vehicle model {model_id!r}: {ep.value} is the spec of {spec.id!r}')
    return spec


def spec_of(model: Any) -> VehicleModelSpec:
    """The spec of a model object (by its ``name``)."""
    return get(model.name)


def make_model(model_id: str, params: Any = None) -> Any:
    """The model object of ``model_id`` for ``params`` (a VehicleParams; None: the defaults)."""
    if params is None:
        from isac_common.vehicle import VehicleParams
        params = VehicleParams()
    return get(model_id).make(params)


def profile_sizes() -> dict[str, tuple[int, int]]:
    """id -> (controls per slot, state size) of every installed model that loads: what
    :func:`isac_common.validation.control_profile` checks a ControlProfile against."""
    out = {}
    for i in ids():
        try:
            s = get(i)
        except VehicleModelError:
            continue
        out[i] = (s.nu, s.nx)
    return out


def clear_cache() -> None:
    """Forget the entry points and specs read so far (tests that install a plugin at run time)."""
    _entry_points.cache_clear()
    get.cache_clear()
