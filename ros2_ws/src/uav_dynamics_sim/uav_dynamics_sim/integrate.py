"""Fixed-step RK4 over piecewise-constant controls (paper eqs. 39-40), with exact step Jacobians.

Two back-ends with the same numbers (to rounding):

* ``'numpy'``: the reference, plain numpy on the vectorised model API (``model.f``,
  ``model.jacobians``); works for any model object with that API;
* ``'numba'``: the compiled kernels of :mod:`_kernels` (the same equation source), used by default
  for :class:`ThreeDofModel` / :class:`SixDofModel` when numba is installed (a model of another
  package, ``model_id`` None, runs the numpy reference).

The discrete sensitivities ``A_k = d x_{k+1} / d x_k`` and ``B_k = d x_{k+1} / d u_slot(k)`` are the
exact derivatives of the RK4 map (chain rule through the four stages), so a discrete adjoint built
from them gives the exact gradient of the discretised objective.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from . import _kernels

__all__ = ['Rollout', 'rollout', 'rollout_with_sensitivities', 'rk4_step', 'rk4_step_with_jacobians',
           'advance_held', 'resolve_backend', 'NUMBA_AVAILABLE']

NUMBA_AVAILABLE = _kernels.AVAILABLE


@dataclass
class Rollout:
    """Result of :func:`rollout` / :func:`rollout_with_sensitivities`.

    ``t`` (P*K+1,), ``x`` (P*K+1, nx), ``slot_of_step`` (P*K,) = slot index n of step k;
    ``A_k`` (P*K, nx, nx) and ``B_k`` (P*K, nx, nu) only from :func:`rollout_with_sensitivities`.
    """

    t: np.ndarray
    x: np.ndarray
    slot_of_step: np.ndarray
    controls: np.ndarray
    slot_duration: float
    steps_per_slot: int
    dt: float
    model_name: str
    backend: str
    A_k: Optional[np.ndarray] = None
    B_k: Optional[np.ndarray] = None

    @property
    def slot_times(self) -> np.ndarray:
        """tau_0 .. tau_P (P+1,)."""
        return self.t[::self.steps_per_slot]

    @property
    def x_slot_boundaries(self) -> np.ndarray:
        """States at tau_0 .. tau_P (P+1, nx)."""
        return self.x[::self.steps_per_slot]

    @property
    def u_of_step(self) -> np.ndarray:
        """Control applied during each step (P*K, nu)."""
        return self.controls[self.slot_of_step]


def resolve_backend(model, backend: str = 'auto') -> str:
    """'numba' if requested/available and the model has a compiled kernel, else 'numpy'."""
    if backend not in ('auto', 'numba', 'numpy'):
        raise ValueError(f"backend: expected 'auto', 'numba' or 'numpy', got {backend!r}")
    has_kernel = NUMBA_AVAILABLE and getattr(model, 'model_id', None) in (0, 1, 2) and hasattr(model, 'p')
    if backend == 'numba' and not has_kernel:
        raise ValueError('backend: numba requested but not available for this model')
    if backend == 'auto':
        return 'numba' if has_kernel else 'numpy'
    return backend


def _check(model, x0, controls, slot_duration, steps_per_slot):
    x0 = np.ascontiguousarray(x0, dtype=np.float64).reshape(-1)
    controls = np.ascontiguousarray(controls, dtype=np.float64)
    if controls.ndim == 1 and model.nu == 1:
        controls = controls[:, None]
    if x0.shape != (model.nx,):
        raise ValueError(f'x0: expected shape ({model.nx},), got {x0.shape}')
    if controls.ndim != 2 or controls.shape[1] != model.nu:
        raise ValueError(f'controls: expected shape (P, {model.nu}), got {controls.shape}')
    if controls.shape[0] < 1:
        raise ValueError('controls: need at least one slot')
    if not np.all(np.isfinite(controls)) or not np.all(np.isfinite(x0)):
        raise ValueError('x0/controls: must be finite')
    K = int(steps_per_slot)
    if K != steps_per_slot or K < 1:
        raise ValueError(f'steps_per_slot: expected a positive integer, got {steps_per_slot!r}')
    T = float(slot_duration)
    if not T > 0.0:
        raise ValueError(f'slot_duration: must be > 0, got {slot_duration!r}')
    return x0, controls, T, K


def _time_grid(P: int, K: int, T: float) -> np.ndarray:
    # (k / K) * T is exact at the slot boundaries k = n K, so slot times are n*T bit-for-bit.
    return (np.arange(P * K + 1) / K) * T


def rk4_step(model, x, u, dt: float, extra=None) -> np.ndarray:
    """One classical RK4 step with u constant (numpy reference; vectorised over leading axes).
    ``extra`` (nx,) is a constant added to xdot (the plant's disturbance accelerations)."""
    x = np.asarray(x, dtype=np.float64)
    e = 0.0 if extra is None else np.asarray(extra, dtype=np.float64)
    k1 = model.f(x, u) + e
    k2 = model.f(x + 0.5 * dt * k1, u) + e
    k3 = model.f(x + 0.5 * dt * k2, u) + e
    k4 = model.f(x + dt * k3, u) + e
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def advance_held(model, x, u, dt: float, n_steps: int, extra=None, clamped=None, backend: str = 'auto'
                 ) -> np.ndarray:
    """``n_steps`` RK4 steps of ``dt`` from x with the control u (and ``extra`` xdot) held: the
    plant's zero-order hold over one control period.  Returns the new state.

    ``clamped`` (5,) int64, models with rotors (6-DoF) only: entry i < 4 incremented per step at whose start
    rotor i's demanded xi_i^2 lies outside [0, xi_max^2], entry 4 if any rotor's does (time in
    saturation = count * dt).
    """
    be = resolve_backend(model, backend)
    x = np.array(x, dtype=np.float64).reshape(-1)
    u = np.ascontiguousarray(u, dtype=np.float64).reshape(-1)
    e = np.zeros(model.nx) if extra is None else np.ascontiguousarray(extra, dtype=np.float64)
    cl = np.zeros(5, dtype=np.int64) if clamped is None else clamped
    if be == 'numba':
        _kernels.rk4_held(model.model_id, x, u, float(dt), int(n_steps), model.p, e, cl)
        return x
    hi = model.params.max_rotor_speed_squared if hasattr(model, 'rotor_speeds_squared') else None
    for _ in range(int(n_steps)):
        if hi is not None:
            out = (model.rotor_speeds_squared(x, u) < 0.0) | (model.rotor_speeds_squared(x, u) > hi)
            cl[:4] += out
            cl[4] += bool(out.any())
        x = rk4_step(model, x, u, dt, e)
    return x


def rk4_step_with_jacobians(model, x, u, dt: float):
    """RK4 step and its exact Jacobians (x_next, A_d, B_d), numpy reference for one state."""
    x = np.asarray(x, dtype=np.float64)
    n = model.nx
    eye = np.eye(n)
    k1 = model.f(x, u)
    A1, B1 = model.jacobians(x, u)
    D1x, D1u = A1, B1
    x2 = x + 0.5 * dt * k1
    k2 = model.f(x2, u)
    A2, B2 = model.jacobians(x2, u)
    D2x = A2 @ (eye + 0.5 * dt * D1x)
    D2u = 0.5 * dt * (A2 @ D1u) + B2
    x3 = x + 0.5 * dt * k2
    k3 = model.f(x3, u)
    A3, B3 = model.jacobians(x3, u)
    D3x = A3 @ (eye + 0.5 * dt * D2x)
    D3u = 0.5 * dt * (A3 @ D2u) + B3
    x4 = x + dt * k3
    k4 = model.f(x4, u)
    A4, B4 = model.jacobians(x4, u)
    D4x = A4 @ (eye + dt * D3x)
    D4u = dt * (A4 @ D3u) + B4
    xn = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    Ad = eye + (dt / 6.0) * (D1x + 2.0 * D2x + 2.0 * D3x + D4x)
    Bd = (dt / 6.0) * (D1u + 2.0 * D2u + 2.0 * D3u + D4u)
    return xn, Ad, Bd


def rollout(model, x0, controls, slot_duration: float, steps_per_slot: int, backend: str = 'auto') -> Rollout:
    """Integrate (40) from x0 with controls (P, nu) held constant on each slot of ``slot_duration``,
    using ``steps_per_slot`` RK4 steps per slot (step dt = slot_duration / steps_per_slot)."""
    x0, controls, T, K = _check(model, x0, controls, slot_duration, steps_per_slot)
    P = controls.shape[0]
    dt = T / K
    be = resolve_backend(model, backend)
    xs = np.empty((P * K + 1, model.nx))
    if be == 'numba':
        _kernels.rk4_rollout(model.model_id, x0, controls, K, dt, model.p, xs)
    else:
        xs[0] = x0
        for s, u in enumerate(np.repeat(controls, K, axis=0)):      # (39): u held over the slot's K steps
            xs[s + 1] = rk4_step(model, xs[s], u, dt)
    return Rollout(t=_time_grid(P, K, T), x=xs, slot_of_step=np.repeat(np.arange(P), K), controls=controls,
                   slot_duration=T, steps_per_slot=K, dt=dt, model_name=model.name, backend=be)


def rollout_with_sensitivities(model, x0, controls, slot_duration: float, steps_per_slot: int,
                               backend: str = 'auto') -> Rollout:
    """As :func:`rollout`, plus per-step exact discrete Jacobians ``A_k`` (P*K, nx, nx) and
    ``B_k`` (P*K, nx, nu) of the RK4 map x_{k+1} = Phi(x_k, u_slot(k))."""
    x0, controls, T, K = _check(model, x0, controls, slot_duration, steps_per_slot)
    if getattr(model, 'model_id', None) == 2:
        raise ValueError('rollout_with_sensitivities: the saturated plant model has no Jacobians')
    P = controls.shape[0]
    dt = T / K
    be = resolve_backend(model, backend)
    n, nu = model.nx, model.nu
    xs = np.empty((P * K + 1, n))
    Ad = np.empty((P * K, n, n))
    Bd = np.empty((P * K, n, nu))
    if be == 'numba':
        _kernels.rk4_rollout_sens(model.model_id, x0, controls, K, dt, model.p, xs, Ad, Bd)
    else:
        xs[0] = x0
        for s, u in enumerate(np.repeat(controls, K, axis=0)):
            xs[s + 1], Ad[s], Bd[s] = rk4_step_with_jacobians(model, xs[s], u, dt)
    return Rollout(t=_time_grid(P, K, T), x=xs, slot_of_step=np.repeat(np.arange(P), K), controls=controls,
                   slot_duration=T, steps_per_slot=K, dt=dt, model_name=model.name, backend=be, A_k=Ad, B_k=Bd)
