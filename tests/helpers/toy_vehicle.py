"""A vehicle model from outside the product, for tests/test_vehicle_models.py: the test declares it
through the metadata of a test-only distribution (entry point group ``isac.vehicle_models``, and a
scheme flying it in group ``isac.schemes``), never by editing the product.

``toy-pm``: a point mass that commands its horizontal acceleration directly, with the drag of (13):
state (x, y, vx, vy), controls (ax, ay) in [-A_MAX, A_MAX] m/s^2,

    x'' = ax - K_d |vx| vx / m + a_ext_x,   y'' = ay - K_d |vy| vy / m + a_ext_y.

No numba kernel: the product integrates it with its numpy reference.  ``TOYV`` is the scheme that
plans with it (Algorithm 1's dynamic scheme, as P1 / P2), started at p_I with the mean velocity
(p_F - p_I) / T.  ``TOYX`` is a scheme whose model is registered nowhere.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from isac_planner.schemes import PlotStyle, SchemeSpec
from uav_dynamics_sim.models import VehicleModel
from uav_dynamics_sim.vehicle_models import POSITION_VELOCITY, VehicleModelSpec

MODEL_ID = 'toy-pm'
A_MAX = 6.0               # [m/s^2] per axis: below the plant's tilt-limited authority (~8 m/s^2)


class ToyPointMass(VehicleModel):
    """The equations above as the tables of :class:`uav_dynamics_sim.models.VehicleModel`."""

    name = MODEL_ID
    nx = 4
    nu = 2
    _kin = ((0, 2), (1, 3))                         # x' = vx, y' = vy
    _acc_rows = (2, 3)
    _jac_table = ((0, 2, 2), (0, 3, 3), (1, 2, 0), (1, 3, 1))   # dvx'/dvx, dvy'/dvy, dvx'/dax, dvy'/day

    def __init__(self, params: Any = None) -> None:
        super().__init__(params)
        self.control_lower = np.array([-A_MAX, -A_MAX])
        self.control_upper = np.array([A_MAX, A_MAX])

    def _accel(self, x: np.ndarray, u: np.ndarray) -> tuple:
        c = self.params.k_d / self.params.mass
        a = self.external_accel
        return (u[..., 0] - c * np.abs(x[..., 2]) * x[..., 2] + a[0],
                u[..., 1] - c * np.abs(x[..., 3]) * x[..., 3] + a[1])

    def _partials(self, x: np.ndarray, u: np.ndarray) -> tuple:
        c = self.params.k_d / self.params.mass
        one = np.ones(np.broadcast_shapes(x.shape[:-1], u.shape[:-1]))
        return -2.0 * c * np.abs(x[..., 2]), -2.0 * c * np.abs(x[..., 3]), one, one


def _invert(model: Any, vel: np.ndarray, acc: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """The acceleration plus the drag, clipped to the box."""
    c = model.params.k_d / model.params.mass
    return np.clip(acc + c * np.abs(vel) * vel, -upper, upper)


SPEC = VehicleModelSpec(id=MODEL_ID, description='toy: point mass, acceleration commanded', state=POSITION_VELOCITY,
                        controls=('ax', 'ay'), make=ToyPointMass, control_scale=lambda m: m.control_upper.copy(),
                        invert=_invert)


def _build(scn: Any, opts: Any) -> Any:
    from isac_planner.planner import DynamicScheme
    return DynamicScheme(scn, SCHEME, opts)


def _start(scn: Any) -> np.ndarray:
    p0, p1 = np.asarray(scn.start, float), np.asarray(scn.goal, float)
    return np.concatenate([p0, (p1 - p0) / scn.horizon_s])


SCHEME = SchemeSpec(name='TOYV', description='toy: the point-mass vehicle model', model=MODEL_ID,
                    initial_state=_start, build=_build, replan=None,
                    style=PlotStyle(colour='purple', marker='v', linestyle=':', label='toy vehicle', draw_order=6))
UNKNOWN_MODEL = SchemeSpec(name='TOYX', description='toy: a model registered nowhere', model='no-such-model',
                           initial_state=_start, build=_build, replan=None,
                           style=PlotStyle(colour='purple', marker='x', linestyle=':', label='toy x'))

ENTRY_POINTS = (f'[isac.vehicle_models]\n{MODEL_ID} = toy_vehicle:SPEC\n\n'
                '[isac.schemes]\nTOYV = toy_vehicle:SCHEME\nTOYX = toy_vehicle:UNKNOWN_MODEL\n')


def write_distribution(directory: Any) -> None:
    """A minimal installed distribution in ``directory`` (put it on sys.path) declaring the model
    and the two schemes."""
    from pathlib import Path
    from plugin_site import write_distribution as write
    write(Path(directory), 'isac-toy-vehicle', ENTRY_POINTS)
