"""Initial trajectory of Algorithm 1 (the paper leaves it open).

Reference path: the cubic Hermite curve from p_I with the model's initial velocity (38d) to p_F
with the mean velocity (p_F - p_I) / T, sampled at the RK4 grid.  (P0 starts from the straight line
p_I -> p_F at constant speed.)  The controls that fly it are found by a short feasibility solve: a
bounded Gauss-Newton least-squares fit (scipy ``least_squares``, 'trf') of the rolled-out positions at
every grid point to the reference, with the terminal position weighted strongly and a small
control regularisation; the Jacobian is the forward sensitivity (61) of the RK4 rollout.
The 3-DoF start is the exact inversion of (13) along the reference (chi, delta from the required
acceleration at each slot's midpoint).  The 6-DoF start comes from a receding-horizon fit: slot by
slot, the torques of the next ``H`` slots are fitted (small least squares) to the reference position
and velocity over those slots from the current state, and the first slot's torque is kept; this
stabilises the attitude (a torque held for a whole slot is a large manoeuvre), which a global fit
from zero torque does not manage on long slots.
"""
from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from isac_common.scenario import Scenario
from uav_dynamics_sim.integrate import rollout_with_sensitivities

from ._sens import forward_sensitivities
from .options import PlannerOptions
from .sqp import ControlScaler


def hermite_reference(scn: Scenario, v0: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cubic Hermite position, velocity, acceleration (len(t), 2) from (p_I, v0) to (p_F, mean velocity)."""
    T = scn.horizon_s
    p0, p1 = np.asarray(scn.start, float), np.asarray(scn.goal, float)
    v1 = (p1 - p0) / T
    s = (np.asarray(t, float) / T)[:, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    a00, a10, a01, a11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
    pos = h00 * p0 + h10 * T * v0 + h01 * p1 + h11 * T * v1
    vel = (d00 * p0 + d10 * T * v0 + d01 * p1 + d11 * T * v1) / T
    acc = (a00 * p0 + a10 * T * v0 + a01 * p1 + a11 * T * v1) / T**2
    return pos, vel, acc


def straight_line(scn: Scenario, t: np.ndarray) -> np.ndarray:
    """Constant-speed straight line p_I -> p_F (the P0 start)."""
    s = (np.asarray(t, float) / scn.horizon_s)[:, None]
    return (1 - s) * np.asarray(scn.start, float) + s * np.asarray(scn.goal, float)


def _three_dof_inversion(scn: Scenario, model: Any, t_mid: np.ndarray) -> np.ndarray:
    """(chi, delta) per slot that realise the reference acceleration plus drag in (13)."""
    x0 = np.asarray(scn.initial_state_3dof, float)
    _, vel, acc = hermite_reference(scn, x0[2:4], t_mid)
    p = model.params
    req = acc + p.k_d * np.abs(vel) * vel / p.mass
    chi = np.clip(np.arctan(np.linalg.norm(req, axis=1) / p.g), 0.05, p.chi_max)
    delta = np.unwrap(np.arctan2(req[:, 1], req[:, 0]))
    return np.column_stack([chi, delta])


def _receding_horizon_6dof(model: Any, x0: np.ndarray, ref: np.ndarray, vel_ref: np.ndarray, P: int,
                           K: int, Ts: float, scaler: ControlScaler, vcap: float, H: int = 3) -> np.ndarray:
    """Greedy slot-by-slot fit of H-slot torque sequences to the reference (first slot kept)."""
    from uav_dynamics_sim.integrate import rollout
    nu = model.nu
    u = np.zeros((P, nu))
    x = np.asarray(x0, float).copy()
    lo, hi = scaler.lo[:nu], scaler.hi[:nu]
    tv = Ts  # velocity error weighted by one slot duration (metres)
    guess = np.zeros(H * nu)
    for n in range(P):
        h = min(H, P - n)
        seg = slice(n * K, (n + h) * K + 1)
        r_p, r_v = ref[seg][1:], vel_ref[seg][1:]
        w = np.linspace(0.3, 1.0, len(r_p))[:, None]

        def res(z):
            uu = z.reshape(h, nu) * scaler.scale
            xs = rollout(model, x, uu, Ts, K).x[1:]
            # mild penalty on attitude rates keeps the fit away from tumbling solutions
            sp = np.sqrt(np.sum(xs[:, 2:4] ** 2, axis=1))
            over = 10.0 * np.maximum(0.0, sp - vcap)
            return np.concatenate([(w * (xs[:, :2] - r_p)).ravel(), (w * tv * (xs[:, 2:4] - r_v)).ravel(), over,
                                   0.5 * xs[::K // 2 or 1, 7:10].ravel(), 1e-2 * z])

        z0 = guess[:h * nu]
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            sol = least_squares(res, z0, bounds=(np.tile(lo, h), np.tile(hi, h)), method='trf',
                                max_nfev=30, xtol=1e-8)
        zz = sol.x.reshape(h, nu)
        u[n] = zz[0] * scaler.scale
        x = rollout(model, x, u[n:n + 1], Ts, K).x[-1]
        guess = np.concatenate([zz[1:].ravel(), np.zeros(nu)])
        guess = np.concatenate([guess, np.zeros(max(0, H * nu - len(guess)))])[:H * nu]
    return u


def initial_controls(scn: Scenario, model: Any, x0: np.ndarray, steps_per_slot: int,
                     opts: PlannerOptions) -> tuple[np.ndarray, str]:
    """Controls (P, nu) whose rollout follows the Hermite reference and ends near p_F."""
    P, K = scn.num_slots, steps_per_slot
    Ts = scn.horizon_s / P
    t = (np.arange(P * K + 1) / K) * Ts
    ref, vel_ref, _ = hermite_reference(scn, np.asarray(x0[2:4], float), t)
    scaler = ControlScaler(model, opts, P)
    if model.name == '3dof':
        u0 = _three_dof_inversion(scn, model, (np.arange(P) + 0.5) * Ts)
    else:
        u0 = _receding_horizon_6dof(model, x0, ref, vel_ref, P, K, Ts, scaler, 0.95 * scn.v_max)
    sub = np.arange(K // 2, P * K + 1, max(1, K // 5))        # every fifth of a slot
    w_term = 10.0
    vcap = 0.97 * scn.v_max
    reg = 1e-3

    def resid_jac(z):
        u = scaler.to_u(z)
        ro = rollout_with_sensitivities(model, x0, u, Ts, K)
        S = forward_sensitivities(ro.A_k, ro.B_k, ro.slot_of_step, P, 4)
        zs = np.tile(scaler.scale, P)
        v = ro.x[sub, 2:4]
        sp = np.sqrt(np.sum(v * v, axis=1))
        over = np.maximum(0.0, sp - vcap)
        r_sp = 10.0 * over     # hinge on the speed (fixed residual count; zero rows when inactive)
        J_sp = 10.0 * np.einsum('kd,kdc->kc', np.where(over[:, None] > 0, v / sp[:, None], 0.0),
                                S[sub, 2:4]) * zs
        r_path = (ro.x[sub, :2] - ref[sub]).ravel() / np.sqrt(len(sub))
        J_path = S[sub, 0:2].reshape(-1, P * model.nu) * zs / np.sqrt(len(sub))
        r_term = w_term * (ro.x[-1, :2] - ref[-1])
        J_term = w_term * S[-1, 0:2] * zs
        r = np.concatenate([r_path, r_term, r_sp, reg * z])
        J = np.vstack([J_path, J_term, J_sp.reshape(-1, len(z)), reg * np.eye(len(z))])
        return r, J

    cache: dict = {}

    def fun(z):
        k = z.tobytes()
        if k not in cache:
            cache.clear()
            cache[k] = resid_jac(z)
        return cache[k][0]

    def jac(z):
        fun(z)
        return cache[z.tobytes()][1]

    z0 = np.clip(scaler.to_z(u0), scaler.lo, scaler.hi)
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        res = least_squares(fun, z0, jac=jac, bounds=(scaler.lo, scaler.hi), method='trf',
                            max_nfev=opts.init_maxiter, xtol=1e-10, ftol=1e-10)
    u = scaler.clip_u(scaler.to_u(res.x))
    return u, f'initial feasibility fit: {res.nfev} evaluations, cost {res.cost:.4g} ({res.message})'
