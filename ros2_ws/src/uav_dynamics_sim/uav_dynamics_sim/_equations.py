"""The model equations, written exactly once.

Every function here uses only element-wise numpy operations (``np.tan``, ``np.abs``, ``np.sqrt``,
``np.maximum``, arithmetic) on its scalar-or-array arguments, so the *same source* serves two
back-ends:

* called with numpy arrays it is the vectorised, pure-numpy reference (``models.py``);
* compiled with ``numba.njit`` it is the scalar kernel of the fast RK4 loops (``_kernels.py``).

Parameters are passed as the float vector built by :func:`param_vector` (index constants below),
which both back-ends can index.
"""
from __future__ import annotations

import numpy as np

try:
    # register_jitable leaves the function a normal Python function and also makes it callable
    # (compiled) from numba code: the single-source mechanism.
    from numba.extending import register_jitable as _jitable
except Exception:  # pragma: no cover - numba missing: plain Python/numpy only
    def _jitable(fn):
        return fn

# Layout of the parameter vector (shared by numpy and numba back-ends).
P_MASS, P_G, P_L, P_KP, P_KM, P_KD, P_KDX, P_KDY, P_KDMX, P_KDMY, P_KDMZ, P_IM, P_IXX, P_IYY, P_IZZ = range(15)
P_XI_SQ_MAX = 15        # xi_max^2 of the rotors (the plant's saturation, eq6_accel_plant)
# A constant external horizontal acceleration (x, y) [m/s^2] on the translational rows of (13) and
# (36) (beyond the paper: a force / mass the vehicle does not produce, e.g. an estimated wind in a
# receding-horizon replan).  0 by default: x + 0.0 is x, so plans without it are unchanged.
P_AX_EXT, P_AY_EXT = 16, 17
N_PARAMS = 18

# Floor of the sqrt argument when recovering rotor speeds xi_i = sqrt(xi_i^2): a control that asks
# for a negative xi_i^2 is physically infeasible (reported by control_feasibility); the model keeps
# running with xi_i = sqrt(XI_SQ_FLOOR) so that the gyroscopic term (18) stays finite and the
# Jacobian of the clamped branch is consistently zero.
XI_SQ_FLOOR = 1e-9


def param_vector(params, external_accel=(0.0, 0.0)) -> np.ndarray:
    """Pack ``VehicleParams`` (and the external acceleration (x, y) [m/s^2], default none) into
    the float64 vector indexed by the ``P_*`` constants."""
    v = np.empty(N_PARAMS, dtype=np.float64)
    v[P_MASS] = params.mass
    v[P_G] = params.g
    v[P_L] = params.arm_length
    v[P_KP] = params.k_p
    v[P_KM] = params.k_m
    v[P_KD] = params.k_d
    v[P_KDX] = params.k_dx
    v[P_KDY] = params.k_dy
    v[P_KDMX] = params.k_dmx
    v[P_KDMY] = params.k_dmy
    v[P_KDMZ] = params.k_dmz
    v[P_IM] = params.i_m
    v[P_IXX] = params.i_xx
    v[P_IYY] = params.i_yy
    v[P_IZZ] = params.i_zz
    v[P_XI_SQ_MAX] = params.max_rotor_speed_squared
    v[P_AX_EXT] = float(external_accel[0])
    v[P_AY_EXT] = float(external_accel[1])
    return v


# --------------------------------------------------------------------------------------------
# 3-DoF point-mass model, eq. (13): state (x, y, vx, vy), controls (chi, delta).
# --------------------------------------------------------------------------------------------
@_jitable
def eq3_accel(vx, vy, chi, delta, p):
    """Accelerations of (13): x'' = g tan(chi) cos(delta) - K_d |vx| vx / m, same for y with sin
    (plus the external acceleration ``P_AX_EXT``, ``P_AY_EXT``, zero by default)."""
    m = p[P_MASS]
    g = p[P_G]
    kd = p[P_KD]
    tc = np.tan(chi)
    ax = g * tc * np.cos(delta) - kd * np.abs(vx) * vx / m + p[P_AX_EXT]
    ay = g * tc * np.sin(delta) - kd * np.abs(vy) * vy / m + p[P_AY_EXT]
    return ax, ay


@_jitable
def eq3_partials(vx, vy, chi, delta, p):
    """Non-trivial partials of (13): (dax/dvx, dax/dchi, dax/ddelta, day/dvy, day/dchi, day/ddelta)."""
    m = p[P_MASS]
    g = p[P_G]
    kd = p[P_KD]
    tc = np.tan(chi)
    sec2 = 1.0 + tc * tc
    cd = np.cos(delta)
    sd = np.sin(delta)
    # d(|v| v)/dv = 2 |v| (continuous; the second derivative jumps at v = 0)
    return (-2.0 * kd * np.abs(vx) / m, g * sec2 * cd, -g * tc * sd,
            -2.0 * kd * np.abs(vy) / m, g * sec2 * sd, g * tc * cd)


# --------------------------------------------------------------------------------------------
# 6-DoF model, eq. (36) with the sec(eta) correction: state (33), controls (34).
# --------------------------------------------------------------------------------------------
@_jitable
def eq6_rotor_sq(roll, pitch, u1, u2, u3, p):
    """Rotor speeds squared xi_i^2 from the controls (34) and the total lift (20).

    Four linear equations u1 = s2 - s4, u2 = s3 - s1, u3 = s1 + s3 - s2 - s4,
    s1 + s2 + s3 + s4 = S = m g / (K_p cos(zeta) cos(eta)) have the closed-form solution
    s1 = (S + u3 - 2 u2)/4, s2 = (S - u3 + 2 u1)/4, s3 = (S + u3 + 2 u2)/4, s4 = (S - u3 - 2 u1)/4.
    Returns (s1, s2, s3, s4, S).
    """
    S = p[P_MASS] * p[P_G] / (p[P_KP] * np.cos(roll) * np.cos(pitch))
    s1 = 0.25 * (S + u3 - 2.0 * u2)
    s2 = 0.25 * (S - u3 + 2.0 * u1)
    s3 = 0.25 * (S + u3 + 2.0 * u2)
    s4 = 0.25 * (S - u3 - 2.0 * u1)
    return s1, s2, s3, s4, S


# d xi_i^2 / d (u1, u2, u3) of :func:`eq6_rotor_sq` (constant: the mixing is linear in u).
EQ6_ROTOR_SQ_DU = ((0.0, -0.5, 0.25), (0.5, 0.0, -0.25), (0.0, 0.5, 0.25), (-0.5, 0.0, -0.25))


@_jitable
def eq6_rotor_sq_partials(roll, pitch, p):
    """d xi_i^2 / d roll and d xi_i^2 / d pitch of :func:`eq6_rotor_sq` (the same for every rotor i).

    Only the lift S(zeta, eta) = m g / (K_p cos(zeta) cos(eta)) of (20) depends on the attitude, and
    xi_i^2 = S/4 + (linear in u), so d xi_i^2/d zeta = S tan(zeta) / 4, d xi_i^2/d eta = S tan(eta) / 4.
    """
    S = p[P_MASS] * p[P_G] / (p[P_KP] * np.cos(roll) * np.cos(pitch))
    return 0.25 * S * np.tan(roll), 0.25 * S * np.tan(pitch)


@_jitable
def eq6_lambda(roll, pitch, u1, u2, u3, p):
    """Lambda = -xi1 + xi2 - xi3 + xi4 of (18), xi_i = sqrt(max(xi_i^2, XI_SQ_FLOOR))."""
    s1, s2, s3, s4, S = eq6_rotor_sq(roll, pitch, u1, u2, u3, p)
    return (-np.sqrt(np.maximum(s1, XI_SQ_FLOOR)) + np.sqrt(np.maximum(s2, XI_SQ_FLOOR))
            - np.sqrt(np.maximum(s3, XI_SQ_FLOOR)) + np.sqrt(np.maximum(s4, XI_SQ_FLOOR)))


@_jitable
def _attitude_terms(roll, pitch, yaw):
    """tan(zeta), tan(eta), cos(eta), cos(gamma), sin(gamma): the attitude terms of the horizontal
    rows of (36) (the thrust direction of (15)), shared by the rows and their partials."""
    return np.tan(roll), np.tan(pitch), np.cos(pitch), np.cos(yaw), np.sin(yaw)


@_jitable
def _eq6_accel_core(vx, vy, roll, pitch, yaw, wr, wp, wy, u1, u2, u3, lam, lift_ratio, p):
    """Rows of (36) for given controls, gyroscopic Lambda (18) and total lift relative to (20).

    ``lift_ratio`` = (sum of the realised xi_i^2) / S of (20): 1 for the model (36) itself, whose
    lift holds the altitude by construction; below 1 when the plant's rotors saturate, which scales
    the horizontal projection of the lift (the thrust direction is that of (15)).
    """
    g = p[P_G]
    m = p[P_MASS]
    tz, te, ce, cg, sg = _attitude_terms(roll, pitch, yaw)
    ax = lift_ratio * g * (te * cg + tz * sg / ce) - p[P_KDX] * np.abs(vx) * vx / m + p[P_AX_EXT]
    ay = lift_ratio * g * (te * sg - tz * cg / ce) - p[P_KDY] * np.abs(vy) * vy / m + p[P_AY_EXT]
    ixx = p[P_IXX]
    iyy = p[P_IYY]
    izz = p[P_IZZ]
    im = p[P_IM]
    lkp = p[P_L] * p[P_KP]
    dwr = (lkp * u1 + (iyy - izz) * wp * wy + im * lam * wp - p[P_KDMX] * np.abs(wr) * wr) / ixx
    dwp = (lkp * u2 + (izz - ixx) * wr * wy - im * lam * wr - p[P_KDMY] * np.abs(wp) * wp) / iyy
    dwy = (p[P_KM] * u3 + (ixx - iyy) * wr * wp - p[P_KDMZ] * np.abs(wy) * wy) / izz
    return ax, ay, dwr, dwp, dwy


@_jitable
def eq6_accel(vx, vy, roll, pitch, yaw, wr, wp, wy, u1, u2, u3, p):
    """Second-order rows of (36): returns (vx', vy', roll'', pitch'', yaw'').

    Translational rows: the paper prints csc(eta) in (21)/(36); deriving from the lift direction
    (15) with the total lift (20) gives sec(eta) = 1/cos(eta) instead (the printed form is also
    singular at level flight), so we use
        x'' = g (tan(eta) cos(gamma) + tan(zeta) sin(gamma) / cos(eta)) - K_dx |vx| vx / m,
        y'' = g (tan(eta) sin(gamma) - tan(zeta) cos(gamma) / cos(eta)) - K_dy |vy| vy / m.
    Rotational rows as (36): propeller torques (17) with l K_p u1, l K_p u2, K_m u3, the
    Coriolis terms, the gyroscopic term I_m Lambda (18) and friction torques (19) written as
    sign(w) K w^2 = K |w| w.
    """
    lam = eq6_lambda(roll, pitch, u1, u2, u3, p)
    return _eq6_accel_core(vx, vy, roll, pitch, yaw, wr, wp, wy, u1, u2, u3, lam, 1.0, p)


@_jitable
def eq6_rotor_saturate(roll, pitch, u1, u2, u3, p):
    """The controls the rotors realise when each xi_i^2 is clamped to [0, xi_max^2].

    Motors cannot pull (xi_i^2 >= 0) nor exceed xi_max^2 (``P_XI_SQ_MAX``).  With d_i = clamped
    - demanded xi_i^2 (zero for a rotor inside its range), the realised controls of (34) are
    u1 + d2 - d4, u2 + d3 - d1, u3 + d1 + d3 - d2 - d4 (bit-identical to u when no rotor
    clamps) and the realised lift is S + sum d_i.  Returns (u1', u2', u3', Lambda', S'/S, n)
    with Lambda' of (18) from the clamped speeds and n the number of clamped rotors.
    """
    s1, s2, s3, s4, S = eq6_rotor_sq(roll, pitch, u1, u2, u3, p)
    hi = p[P_XI_SQ_MAX]
    c1 = np.minimum(np.maximum(s1, 0.0), hi)
    c2 = np.minimum(np.maximum(s2, 0.0), hi)
    c3 = np.minimum(np.maximum(s3, 0.0), hi)
    c4 = np.minimum(np.maximum(s4, 0.0), hi)
    d1 = c1 - s1
    d2 = c2 - s2
    d3 = c3 - s3
    d4 = c4 - s4
    lam = (-np.sqrt(np.maximum(c1, XI_SQ_FLOOR)) + np.sqrt(np.maximum(c2, XI_SQ_FLOOR))
           - np.sqrt(np.maximum(c3, XI_SQ_FLOOR)) + np.sqrt(np.maximum(c4, XI_SQ_FLOOR)))
    n = 1.0 * (d1 != 0.0) + 1.0 * (d2 != 0.0) + 1.0 * (d3 != 0.0) + 1.0 * (d4 != 0.0)
    return (u1 + d2 - d4, u2 + d3 - d1, u3 + d1 + d3 - d2 - d4, lam, 1.0 + (d1 + d2 + d3 + d4) / S, n)


@_jitable
def eq6_accel_plant(vx, vy, roll, pitch, yaw, wr, wp, wy, u1, u2, u3, p):
    """The plant's rows of (36): :func:`eq6_accel` with every rotor saturated in [0, xi_max^2]
    (:func:`eq6_rotor_saturate`); equal to :func:`eq6_accel` while no rotor clamps."""
    v1, v2, v3, lam, ratio, _ = eq6_rotor_saturate(roll, pitch, u1, u2, u3, p)
    return _eq6_accel_core(vx, vy, roll, pitch, yaw, wr, wp, wy, v1, v2, v3, lam, ratio, p)


@_jitable
def eq6_trim_attitude(ax, ay, vx, vy, yaw, bmax, p):
    """Invert the translational rows of (36): roll zeta, pitch eta giving the horizontal
    acceleration (ax, ay) at velocity (vx, vy) and yaw gamma.

    b = a - a_ext + K_d |v| v / m (a_ext: ``P_AX_EXT``, ``P_AY_EXT``, zero by default);
    b_x cos(gamma) + b_y sin(gamma) = g tan(eta),
    b_x sin(gamma) - b_y cos(gamma) = g tan(zeta) / cos(eta).  |b| = g tan(tilt) exactly, so the
    total tilt is limited by scaling b back to |b| <= ``bmax`` (direction kept; ``np.inf`` for no
    limit).  Returns (roll, pitch, limited).
    """
    g = p[P_G]
    m = p[P_MASS]
    bx = ax - p[P_AX_EXT] + p[P_KDX] * np.abs(vx) * vx / m
    by = ay - p[P_AY_EXT] + p[P_KDY] * np.abs(vy) * vy / m
    nb = np.hypot(bx, by)
    limited = nb > bmax
    scale = np.minimum(1.0, bmax / np.maximum(nb, 1e-300))
    bx = bx * scale
    by = by * scale
    cg = np.cos(yaw)
    sg = np.sin(yaw)
    pitch = np.arctan((bx * cg + by * sg) / g)
    roll = np.arctan(np.cos(pitch) * (bx * sg - by * cg) / g)
    return roll, pitch, limited


@_jitable
def eq6_lambda_partials(roll, pitch, u1, u2, u3, p):
    """Lambda and its partials (dL/droll, dL/dpitch, dL/du1, dL/du2, dL/du3).

    Chain rule through xi_i = sqrt(s_i) (d xi_i/d s_i = 1/(2 xi_i), zero on the clamped branch
    s_i <= XI_SQ_FLOOR) and through the lift S(zeta, eta) of (20): dS/dzeta = S tan(zeta),
    dS/deta = S tan(eta).
    """
    s1, s2, s3, s4, S = eq6_rotor_sq(roll, pitch, u1, u2, u3, p)
    x1 = np.sqrt(np.maximum(s1, XI_SQ_FLOOR))
    x2 = np.sqrt(np.maximum(s2, XI_SQ_FLOOR))
    x3 = np.sqrt(np.maximum(s3, XI_SQ_FLOOR))
    x4 = np.sqrt(np.maximum(s4, XI_SQ_FLOOR))
    lam = -x1 + x2 - x3 + x4
    d1 = (s1 > XI_SQ_FLOOR) * 0.5 / x1
    d2 = (s2 > XI_SQ_FLOOR) * 0.5 / x2
    d3 = (s3 > XI_SQ_FLOOR) * 0.5 / x3
    d4 = (s4 > XI_SQ_FLOOR) * 0.5 / x4
    dl_dS = 0.25 * (-d1 + d2 - d3 + d4)
    dl_droll = dl_dS * S * np.tan(roll)
    dl_dpitch = dl_dS * S * np.tan(pitch)
    dl_du1 = 0.5 * (d2 - d4)
    dl_du2 = 0.5 * (d1 - d3)
    dl_du3 = -0.25 * (d1 + d2 + d3 + d4)
    return lam, dl_droll, dl_dpitch, dl_du1, dl_du2, dl_du3


@_jitable
def eq6_partials(vx, vy, roll, pitch, yaw, wr, wp, wy, u1, u2, u3, p):
    """Exact non-trivial partials of :func:`eq6_accel` (A = dh/dx, B = dh/du of (37)).

    Returned in this order (row = accelerated coordinate, column = variable):
    ax: vx, roll, pitch, yaw;  ay: vy, roll, pitch, yaw;
    roll'': roll, pitch, wr, wp, wy, u1, u2, u3;
    pitch'': roll, pitch, wr, wp, wy, u1, u2, u3;
    yaw'': wr, wp, wy, u3.
    """
    g = p[P_G]
    m = p[P_MASS]
    tz, te, ce, cg, sg = _attitude_terms(roll, pitch, yaw)
    sec2z = 1.0 + tz * tz
    sec2e = 1.0 + te * te
    ax_vx = -2.0 * p[P_KDX] * np.abs(vx) / m
    ax_roll = g * sec2z * sg / ce
    ax_pitch = g * (sec2e * cg + tz * sg * te / ce)
    ax_yaw = g * (-te * sg + tz * cg / ce)
    ay_vy = -2.0 * p[P_KDY] * np.abs(vy) / m
    ay_roll = -g * sec2z * cg / ce
    ay_pitch = g * (sec2e * sg - tz * cg * te / ce)
    ay_yaw = g * (te * cg + tz * sg / ce)

    lam, l_roll, l_pitch, l_u1, l_u2, l_u3 = eq6_lambda_partials(roll, pitch, u1, u2, u3, p)
    ixx = p[P_IXX]
    iyy = p[P_IYY]
    izz = p[P_IZZ]
    im = p[P_IM]
    lkp = p[P_L] * p[P_KP]
    # roll'' = (lKp u1 + (Iyy-Izz) wp wy + Im Lambda wp - Kdmx |wr| wr) / Ixx
    r_roll = im * wp * l_roll / ixx
    r_pitch = im * wp * l_pitch / ixx
    r_wr = -2.0 * p[P_KDMX] * np.abs(wr) / ixx
    r_wp = ((iyy - izz) * wy + im * lam) / ixx
    r_wy = (iyy - izz) * wp / ixx
    r_u1 = (lkp + im * wp * l_u1) / ixx
    r_u2 = im * wp * l_u2 / ixx
    r_u3 = im * wp * l_u3 / ixx
    # pitch'' = (lKp u2 + (Izz-Ixx) wr wy - Im Lambda wr - Kdmy |wp| wp) / Iyy
    q_roll = -im * wr * l_roll / iyy
    q_pitch = -im * wr * l_pitch / iyy
    q_wr = ((izz - ixx) * wy - im * lam) / iyy
    q_wp = -2.0 * p[P_KDMY] * np.abs(wp) / iyy
    q_wy = (izz - ixx) * wr / iyy
    q_u1 = -im * wr * l_u1 / iyy
    q_u2 = (lkp - im * wr * l_u2) / iyy
    q_u3 = -im * wr * l_u3 / iyy
    # yaw'' = (Km u3 + (Ixx-Iyy) wr wp - Kdmz |wy| wy) / Izz
    y_wr = (ixx - iyy) * wp / izz
    y_wp = (ixx - iyy) * wr / izz
    y_wy = -2.0 * p[P_KDMZ] * np.abs(wy) / izz
    y_u3 = p[P_KM] / izz + 0.0 * wy
    return (ax_vx, ax_roll, ax_pitch, ax_yaw,
            ay_vy, ay_roll, ay_pitch, ay_yaw,
            r_roll, r_pitch, r_wr, r_wp, r_wy, r_u1, r_u2, r_u3,
            q_roll, q_pitch, q_wr, q_wp, q_wy, q_u1, q_u2, q_u3,
            y_wr, y_wp, y_wy, y_u3)


# --------------------------------------------------------------------------------------------
# Structure tables: where each equation output / partial goes.  Both back-ends assemble f, A and
# B from these tables, so the layout is also written only once.
# --------------------------------------------------------------------------------------------
# Kinematic rows xdot[r] = x[c] (and the constant 1 in A[r, c]).
EQ3_KIN = ((0, 2), (1, 3))
EQ3_ACC_ROWS = (2, 3)
# (matrix, row, col) for each entry of eq3_partials; matrix 0 = A (d/dx), 1 = B (d/du).
EQ3_JAC = ((0, 2, 2), (1, 2, 0), (1, 2, 1),
           (0, 3, 3), (1, 3, 0), (1, 3, 1))

EQ6_KIN = ((0, 2), (1, 3), (4, 7), (5, 8), (6, 9))
EQ6_ACC_ROWS = (2, 3, 7, 8, 9)
EQ6_JAC = ((0, 2, 2), (0, 2, 4), (0, 2, 5), (0, 2, 6),
           (0, 3, 3), (0, 3, 4), (0, 3, 5), (0, 3, 6),
           (0, 7, 4), (0, 7, 5), (0, 7, 7), (0, 7, 8), (0, 7, 9), (1, 7, 0), (1, 7, 1), (1, 7, 2),
           (0, 8, 4), (0, 8, 5), (0, 8, 7), (0, 8, 8), (0, 8, 9), (1, 8, 0), (1, 8, 1), (1, 8, 2),
           (0, 9, 7), (0, 9, 8), (0, 9, 9), (1, 9, 2))
