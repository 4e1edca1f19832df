"""3-DoF (eq. 13) and 6-DoF (eqs. 33-36) quad-rotor models, vectorised numpy API.

The equations themselves live once in :mod:`uav_dynamics_sim._equations`; this module applies them
to numpy arrays with arbitrary leading (batch) axes.  The numba kernels in
:mod:`uav_dynamics_sim._kernels` compile the very same functions for the RK4 hot loop.  The models
are registered by id in :mod:`uav_dynamics_sim.vehicle_models` (their ``name``); a model of another
package subclasses :class:`VehicleModel` with its own equation tables (numpy only, no kernel).
"""
from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from typing import Optional, Tuple

import numpy as np

from . import _equations as eq
from . import _kernels
from isac_common.vehicle import PLANT_MODEL, VehicleParams

__all__ = ['VehicleModel', 'ThreeDofModel', 'SixDofModel', 'SaturatedSixDofModel', 'Feasibility']


def _prep(x, u, nx: int, nu: int) -> Tuple[np.ndarray, np.ndarray, Tuple[int, ...]]:
    x = np.asarray(x, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    if x.shape[-1:] != (nx,):
        raise ValueError(f'state must have trailing dimension {nx}, got shape {x.shape}')
    if u.shape[-1:] != (nu,):
        raise ValueError(f'control must have trailing dimension {nu}, got shape {u.shape}')
    batch = np.broadcast_shapes(x.shape[:-1], u.shape[:-1])
    return x, u, batch


class VehicleModel:
    """Common machinery: assemble f, A, B from equation tables (those of :mod:`_equations`).

    A subclass sets ``name`` (its registered id), ``nx``, ``nu``, the tables ``_kin`` ((row, state)
    pairs: xdot[row] = x[state]), ``_acc_rows`` (the rows :meth:`_accel` fills) and ``_jac_table``
    ((matrix 0 = A / 1 = B, row, col) of the values :meth:`_partials` returns), ``control_lower`` /
    ``control_upper``, and the two methods.  ``model_id`` selects a compiled kernel of
    :mod:`_kernels` (the product's models); None: the numpy reference only."""

    name: str
    nx: int
    nu: int
    model_id: Optional[int] = None
    _kin: tuple
    _acc_rows: tuple
    _jac_table: tuple

    def __init__(self, params: Optional[VehicleParams] = None) -> None:
        self.params = params if params is not None else VehicleParams()
        self.p = eq.param_vector(self.params)

    @property
    def external_accel(self) -> np.ndarray:
        """The constant external horizontal acceleration (x, y) [m/s^2] of this model (zero unless
        made by :meth:`with_external_accel`)."""
        return self.p[[eq.P_AX_EXT, eq.P_AY_EXT]].copy()

    def with_external_accel(self, accel) -> 'VehicleModel':
        """The same model with the constant external acceleration ``accel`` (x, y) [m/s^2] on its
        translational rows (``_equations.P_AX_EXT``): e.g. an estimated wind force / mass.  Its
        Jacobians are unchanged (a constant term)."""
        a = np.asarray(accel, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f'external acceleration: expected 2 finite numbers, got {accel!r}')
        m = copy.copy(self)
        m.p = eq.param_vector(self.params, a)
        return m

    # Subclasses: unpack x, u into the equation arguments.
    def _accel(self, x: np.ndarray, u: np.ndarray) -> tuple:
        raise NotImplementedError

    def _partials(self, x: np.ndarray, u: np.ndarray) -> tuple:
        raise NotImplementedError

    def _flat(self, x, u, batch):
        X = np.ascontiguousarray(np.broadcast_to(x, batch + (self.nx,)).reshape(-1, self.nx))
        U = np.ascontiguousarray(np.broadcast_to(u, batch + (self.nu,)).reshape(-1, self.nu))
        return X, U

    def f(self, x, u, backend: str = 'numpy') -> np.ndarray:
        """State derivative h(x, u) (eq. 13 resp. 36/37), vectorised over leading axes.

        ``backend='numba'`` evaluates the compiled kernel (same equations) in a loop over the batch.
        """
        x, u, batch = _prep(x, u, self.nx, self.nu)
        if backend == 'numba' and _kernels.AVAILABLE and self.model_id is not None:
            X, U = self._flat(x, u, batch)
            out = np.empty_like(X)
            _kernels.f_batch(self.model_id, X, U, self.p, out)
            return out.reshape(batch + (self.nx,))
        if backend not in ('numpy', 'numba'):
            raise ValueError(f"backend: expected 'numpy' or 'numba', got {backend!r}")
        out = np.empty(batch + (self.nx,))
        for r, c in self._kin:
            out[..., r] = x[..., c]
        for r, a in zip(self._acc_rows, self._accel(x, u)):
            out[..., r] = a
        return out

    def jacobians(self, x, u, backend: str = 'numpy') -> Tuple[np.ndarray, np.ndarray]:
        """Exact analytic A = dh/dx (..., nx, nx) and B = dh/du (..., nx, nu)."""
        x, u, batch = _prep(x, u, self.nx, self.nu)
        if backend == 'numba' and _kernels.AVAILABLE and self.model_id is not None:
            X, U = self._flat(x, u, batch)
            A = np.empty((X.shape[0], self.nx, self.nx))
            B = np.empty((X.shape[0], self.nx, self.nu))
            _kernels.jac_batch(self.model_id, X, U, self.p, A, B)
            return A.reshape(batch + (self.nx, self.nx)), B.reshape(batch + (self.nx, self.nu))
        if backend not in ('numpy', 'numba'):
            raise ValueError(f"backend: expected 'numpy' or 'numba', got {backend!r}")
        A = np.zeros(batch + (self.nx, self.nx))
        B = np.zeros(batch + (self.nx, self.nu))
        for r, c in self._kin:
            A[..., r, c] = 1.0
        mats = (A, B)
        for (m, r, c), val in zip(self._jac_table, self._partials(x, u)):
            mats[m][..., r, c] = val
        return A, B

    def __repr__(self) -> str:
        return f'{type(self).__name__}(name={self.name!r}, nx={self.nx}, nu={self.nu})'


class ThreeDofModel(VehicleModel):
    """Point-mass model (13) in horizontal flight.

    State (x, y, vx, vy); controls (chi, delta): attack angle chi in [0, chi_max] and heading delta
    (unbounded: the heading is an angle and the planner must be free to wrap it).
    """

    name = '3dof'
    nx = 4
    nu = 2
    model_id = 0
    _kin = eq.EQ3_KIN
    _acc_rows = eq.EQ3_ACC_ROWS
    _jac_table = eq.EQ3_JAC

    def __init__(self, params: Optional[VehicleParams] = None) -> None:
        super().__init__(params)
        self.control_lower = np.array([0.0, -np.inf])
        self.control_upper = np.array([self.params.chi_max, np.inf])

    def _accel(self, x, u):
        return eq.eq3_accel(x[..., 2], x[..., 3], u[..., 0], u[..., 1], self.p)

    def _partials(self, x, u):
        return eq.eq3_partials(x[..., 2], x[..., 3], u[..., 0], u[..., 1], self.p)


@dataclass(frozen=True)
class Feasibility:
    """Result of :meth:`SixDofModel.control_feasibility` (arrays over the leading axes)."""

    feasible: np.ndarray          # bool (...,): all xi_i^2 >= 0 and |u_i| <= U_max
    rotor_speeds_squared: np.ndarray   # (..., 4)
    negative_rotor: np.ndarray    # bool (..., 4): xi_i^2 < 0 (rotor speed not real)
    over_bound: np.ndarray        # bool (..., 3): |u_i| > U_i^max (38a)
    min_rotor_speed_squared: np.ndarray  # (...,)
    bound_ratio: np.ndarray       # (...,) max_i |u_i| / U_i^max

    @property
    def all_feasible(self) -> bool:
        return bool(np.all(self.feasible))


class SixDofModel(VehicleModel):
    """Rigid-body model (36) with the sec(eta) correction; state (33), controls (34)/(35).

    State x = (x, y, vx, vy, zeta, eta, gamma, zeta', eta', gamma') with zeta = roll, eta = pitch,
    gamma = yaw; controls u = (u1, u2, u3) in rad^2/s^2 with |u_i| <= U_i^max (38a).
    """

    name = PLANT_MODEL
    nx = 10
    nu = 3
    model_id = 1
    _kin = eq.EQ6_KIN
    _acc_rows = eq.EQ6_ACC_ROWS
    _jac_table = eq.EQ6_JAC

    def __init__(self, params: Optional[VehicleParams] = None) -> None:
        super().__init__(params)
        self.control_upper = np.array(self.params.u_max, dtype=np.float64)
        self.control_lower = -self.control_upper

    def _args(self, x, u):
        return (x[..., 2], x[..., 3], x[..., 4], x[..., 5], x[..., 6], x[..., 7], x[..., 8], x[..., 9],
                u[..., 0], u[..., 1], u[..., 2], self.p)

    def _accel(self, x, u):
        return eq.eq6_accel(*self._args(x, u))

    def _partials(self, x, u):
        return eq.eq6_partials(*self._args(x, u))

    def rotor_speeds_squared(self, x, u) -> np.ndarray:
        """xi_i^2, i = 1..4 (..., 4), from (34) and the total lift (20); may be negative (infeasible)."""
        x, u, batch = _prep(x, u, self.nx, self.nu)
        s1, s2, s3, s4, _ = eq.eq6_rotor_sq(x[..., 4], x[..., 5], u[..., 0], u[..., 1], u[..., 2], self.p)
        return np.stack(np.broadcast_arrays(s1, s2, s3, s4), axis=-1)

    def rotor_speeds_squared_gradients(self, x, u) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(xi^2 (..., 4), d xi^2/dx (..., 4, nx), d xi^2/du (4, nu)) of :meth:`rotor_speeds_squared`."""
        x, u, batch = _prep(x, u, self.nx, self.nu)
        s = self.rotor_speeds_squared(x, u)
        d_roll, d_pitch = eq.eq6_rotor_sq_partials(x[..., 4], x[..., 5], self.p)
        dx = np.zeros(batch + (4, self.nx))
        dx[..., 4] = np.broadcast_to(d_roll, batch)[..., None]
        dx[..., 5] = np.broadcast_to(d_pitch, batch)[..., None]
        return s, dx, np.array(eq.EQ6_ROTOR_SQ_DU)

    def control_feasibility(self, x, u) -> Feasibility:
        """Check that the rotor speeds are real (xi_i^2 >= 0) and |u_i| <= U_i^max (38a)."""
        x, u, batch = _prep(x, u, self.nx, self.nu)
        s = self.rotor_speeds_squared(x, u)
        ub = np.broadcast_to(u, batch + (self.nu,))
        neg = s < 0.0
        ratio = np.abs(ub) / self.control_upper
        over = ratio > 1.0
        feasible = ~(neg.any(axis=-1) | over.any(axis=-1))
        return Feasibility(feasible=feasible, rotor_speeds_squared=s, negative_rotor=neg, over_bound=over,
                           min_rotor_speed_squared=s.min(axis=-1), bound_ratio=ratio.max(axis=-1))

    def hover_rotor_speed(self) -> float:
        """Rotor speed at level hover, sqrt(m g / (4 K_p)) [rad/s]."""
        return math.sqrt(self.params.hover_lift_sum / 4.0)


class SaturatedSixDofModel(SixDofModel):
    """The plant's vehicle: (36) with every rotor saturated in [0, xi_max^2] (motors cannot pull,
    xi_max^2 = max_thrust_to_weight m g / (4 K_p)), ``_equations.eq6_accel_plant``.

    The commanded (u1, u2, u3) and the lift S of (20) are mixed to xi_i^2, clamped, and mixed back;
    the horizontal lift scales with the realised total lift.  Same state and controls as
    :class:`SixDofModel`, identical to it while no rotor clamps.  No Jacobians: it is the ground
    truth the planner never differentiates.
    """

    name = '6dof-plant'
    model_id = 2

    def _accel(self, x, u):
        return eq.eq6_accel_plant(*self._args(x, u))

    def _partials(self, x, u):
        raise NotImplementedError('the saturated plant model has no Jacobians (it is not planned with)')

    def saturation(self, x, u) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(realised controls (..., 3), realised lift over S of (20) (...,), number of clamped
        rotors (...,)) for the commands u at the states x."""
        x, u, batch = _prep(x, u, self.nx, self.nu)
        v1, v2, v3, _, ratio, n = eq.eq6_rotor_saturate(x[..., 4], x[..., 5], u[..., 0], u[..., 1], u[..., 2],
                                                        self.p)
        return (np.stack(np.broadcast_arrays(v1, v2, v3), axis=-1), np.broadcast_to(ratio, batch).copy(),
                np.broadcast_to(n, batch).astype(int))
