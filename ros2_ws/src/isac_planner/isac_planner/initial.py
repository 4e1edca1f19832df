"""Initial trajectory of Algorithm 1 (the paper leaves it open).

Reference path: the cubic Hermite curve from p_I with the model's initial velocity (38d) to p_F
with the mean velocity (p_F - p_I) / T, sampled at the RK4 grid (P0 starts from the same curve,
sampled at the slot boundaries).  The controls that fly it are found by a short feasibility solve: a
bounded Gauss-Newton least-squares fit (scipy ``least_squares``, 'trf') of the rolled-out positions at
every grid point to the reference, with the terminal position weighted strongly and a small
control regularisation; the Jacobian is the forward sensitivity (61) of the RK4 rollout.
A model with an inversion in its spec (3-DoF: (13) solved for chi, delta; ``invert`` of
:mod:`uav_dynamics_sim.vehicle_models`) starts from it along the reference (the required
acceleration at each slot's midpoint).  The 6-DoF start comes from a receding-horizon fit: slot by
slot, the torques of the next ``H`` slots are fitted (small least squares) to the reference position
and velocity over those slots from the current state, and the first slot's torque is kept; this
stabilises the attitude (a torque held for a whole slot is a large manoeuvre), which a global fit
from zero torque does not manage on long slots.  Both 6-DoF fits carry hinge residuals on the rotor
envelope (xi_i^2 kept ``INIT_ROTOR_BAND`` hover units inside [xi_min^2, xi_max^2]), so that the start
of Algorithm 1 is a vehicle that can fly.
"""
from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from scipy.optimize import least_squares

from isac_common.scenario import Scenario
from uav_dynamics_sim import vehicle_models
from uav_dynamics_sim.integrate import rollout, rollout_with_sensitivities

from ._sens import forward_sensitivities
from .options import PlannerOptions
from .exact_penalty import ControlScaler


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


INIT_ROTOR_BAND = 0.1     # the initial fits keep xi_i^2 this many hover units inside the envelope
ROTOR_WEIGHT = 30.0       # residual per hover unit of envelope violation (position residuals are metres)


def _rotor_bounds(model: Any, opts: PlannerOptions) -> tuple[float, float, float]:
    """(lower, upper, xi_h^2): the planning envelope's rotor range shrunk by INIT_ROTOR_BAND."""
    vp = model.params
    sh = vp.hover_rotor_speed_squared
    top = min(opts.envelope(vp).rotor_hi, vp.max_rotor_speed_squared)
    return vp.min_rotor_speed_squared + INIT_ROTOR_BAND * sh, top - INIT_ROTOR_BAND * sh, sh


def _inversion(scn: Scenario, spec: Any, model: Any, v0: np.ndarray, t_mid: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Controls per slot that realise the reference acceleration at the slot midpoints ``t_mid``
    (the spec's inversion of the model, within the planning box ``upper``)."""
    _, vel, acc = hermite_reference(scn, v0, t_mid)
    return spec.invert(model, vel, acc, upper)


def _attitude_for(acc: np.ndarray, vel: np.ndarray, yaw: float, model: Any, max_tilt: float) -> tuple[float, float]:
    """(roll, pitch) whose translational rows of (36) give the horizontal acceleration ``acc`` at
    velocity ``vel`` and yaw ``yaw`` (drag compensated), tilt clipped to ``max_tilt``.

    With A = (a + K_d |v| v / m) / g: tan(eta) = A . (cos g, sin g), tan(zeta) / cos(eta) = A . (sin g, -cos g).
    """
    p = model.params
    A = (np.asarray(acc, float) + np.array([p.k_dx, p.k_dy]) * np.abs(vel) * vel / p.mass) / p.g
    tan_max = np.tan(max_tilt)
    n = np.linalg.norm(A)
    if n > tan_max:
        A = A * tan_max / n
    cg, sg = np.cos(yaw), np.sin(yaw)
    pitch = float(np.arctan(A[0] * cg + A[1] * sg))
    roll = float(np.arctan((A[0] * sg - A[1] * cg) * np.cos(pitch)))
    return roll, pitch


def _attitude_feedback_6dof(model: Any, x0: np.ndarray, ref: np.ndarray, vel_ref: np.ndarray, acc_ref: np.ndarray,
                            P: int, K: int, Ts: float, scaler: ControlScaler, opts: PlannerOptions,
                            max_tilt: float = np.radians(40.0)) -> np.ndarray:
    """Slot by slot: the attitude that a PD law on the reference asks for (desired acceleration ->
    roll/pitch through (36), yaw held at its initial value), reached dead-beat over two slots: the
    torques of slots n and n+1 are fitted (6-variable least squares on the rollout) so that the
    attitude is on target with zero body rates at the end of slot n+1, rotors inside the envelope;
    slot n's torque is kept.  (One constant torque per slot cannot both turn and stop the body: the
    attitude is a double integrator of the torque, and a one-slot fit oscillates.)"""
    nu = model.nu
    u = np.zeros((P, nu))
    x = np.asarray(x0, float).copy()
    lo, hi = scaler.lo[:nu], scaler.hi[:nu]
    s_lo, s_hi, s_h = _rotor_bounds(model, opts)
    vp = model.params
    b = np.array([vp.arm_length * vp.k_p / vp.i_xx, vp.arm_length * vp.k_p / vp.i_yy, vp.k_m / vp.i_zz])
    wn = 0.5                                          # PD bandwidth of the position loop [rad/s]
    kp, kd = wn ** 2, 2.0 * wn
    yaw0 = float(x0[6])
    for n in range(P):
        h = 2 if n + 1 < P else 1
        t_end = min(n + h, P) * K
        a_des = acc_ref[min(n * K + K, P * K)] + kp * (ref[t_end] - (x[:2] + x[2:4] * h * Ts)) + kd * (vel_ref[t_end] - x[2:4])
        r_d, p_d = _attitude_for(a_des, x[2:4], float(x[6]), model, max_tilt)
        target = np.array([r_d, p_d, yaw0])
        # dead-beat guess for the double integrator theta'' = b u over two slots
        th0, om0 = x[4:7], x[7:10]
        if h == 2:
            u1 = (target - th0 - 2.0 * om0 * Ts) / (2.0 * b * Ts ** 2)
            g0 = np.concatenate([u1, -(om0 + b * u1 * Ts) / (b * Ts)])
        else:
            g0 = 2.0 * (target - th0 - om0 * Ts) / (b * Ts ** 2)
        lo_h, hi_h = np.tile(lo, h), np.tile(hi, h)
        wk = np.linspace(0.0, 1.0, h * K)[:, None] ** 2

        def res(z, _x=x, _t=target, _h=h, _wk=wk):
            uu = z.reshape(_h, nu) * scaler.scale
            xs = rollout(model, _x, uu, Ts, K).x[1:]
            rs = model.rotor_speeds_squared(xs, uu[np.arange(_h * K) // K])
            rot = ROTOR_WEIGHT * (np.maximum(0.0, rs - s_hi) + np.maximum(0.0, s_lo - rs)).ravel() / s_h
            return np.concatenate([10.0 * (xs[-1, 4:7] - _t), 10.0 * Ts * xs[-1, 7:10],
                                   (_wk * (xs[:, 4:7] - _t)).ravel() / np.sqrt(_h * K), rot, 1e-3 * z])

        z0 = np.clip(g0 / np.tile(scaler.scale, h), lo_h, hi_h)
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            sol = least_squares(res, z0, bounds=(lo_h, hi_h), method='trf', max_nfev=40, xtol=1e-10)
        u[n] = sol.x[:nu] * scaler.scale
        x = rollout(model, x, u[n:n + 1], Ts, K).x[-1]
    return u


def initial_controls(scn: Scenario, model: Any, x0: np.ndarray, steps_per_slot: int,
                     opts: PlannerOptions) -> tuple[np.ndarray, str]:
    """Controls (P, nu) whose rollout follows the Hermite reference and ends near p_F."""
    P, K = scn.num_slots, steps_per_slot
    Ts = scn.horizon_s / P
    t = (np.arange(P * K + 1) / K) * Ts
    ref, vel_ref, acc_ref = hermite_reference(scn, np.asarray(x0[2:4], float), t)
    scaler = ControlScaler(model, opts, P)
    spec = vehicle_models.spec_of(model)
    if spec.invert is not None:
        u0 = _inversion(scn, spec, model, np.asarray(x0[2:4], float), (np.arange(P) + 0.5) * Ts, scaler.u_hi)
    elif spec.plant_state:
        u0 = _attitude_feedback_6dof(model, x0, ref, vel_ref, acc_ref, P, K, Ts, scaler, opts)
    else:
        raise ValueError(f'vehicle model {spec.id!r}: no initial guess (its spec has no inversion)')
    sub = np.arange(K // 2, P * K + 1, max(1, K // 5))        # every fifth of a slot
    w_term = 10.0
    vcap = 0.97 * scn.v_max
    reg = 1e-3

    six = spec.plant_state          # the rotor envelope of the plant's state
    if six:
        s_lo, s_hi, s_h = _rotor_bounds(model, opts)
    slot_sub = np.minimum(sub // K, P - 1)      # the control acting at (just before) each sub point

    def resid_jac(z):
        u = scaler.to_u(z)
        ro = rollout_with_sensitivities(model, x0, u, Ts, K)
        S = forward_sensitivities(ro.A_k, ro.B_k, ro.slot_of_step, P, 6 if six else 4)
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
        rr, Jr = [r_path, r_term, r_sp], [J_path, J_term, J_sp.reshape(-1, len(z))]
        if six:
            # hinge on the rotor envelope, xi_i^2 at the sub points with the slot's control
            sv, dx, du = model.rotor_speeds_squared_gradients(ro.x[sub], u[slot_sub])   # (m, 4), (m, 4, nx), (4, nu)
            hi, lo = sv > s_hi, sv < s_lo
            r_rot = ROTOR_WEIGHT * (np.where(hi, sv - s_hi, 0.0) + np.where(lo, s_lo - sv, 0.0)) / s_h
            sign = ROTOR_WEIGHT * (hi.astype(float) - lo.astype(float)) / s_h                 # (m, 4)
            J_rot = np.einsum('mi,mid,mdc->mic', sign, dx[:, :, 4:6], S[sub, 4:6])
            for q in range(len(sub)):
                n = slot_sub[q]
                J_rot[q, :, n * model.nu:(n + 1) * model.nu] += sign[q][:, None] * du
            rr.append(r_rot.ravel())
            Jr.append(J_rot.reshape(-1, P * model.nu) * zs)
        r = np.concatenate(rr + [reg * z])
        J = np.vstack(Jr + [reg * np.eye(len(z))])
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
