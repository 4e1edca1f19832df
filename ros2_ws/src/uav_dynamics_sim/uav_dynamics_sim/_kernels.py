"""numba-compiled RK4 kernels built from the single copy of the equations in ``_equations``.

``numba.njit`` is applied to the very functions the numpy API uses, so there is one source of the
model.  If numba is missing, ``AVAILABLE`` is False and callers fall back to the numpy reference.
Model ids: 0 = 3-DoF (13), 1 = 6-DoF (36), 2 = the plant: 6-DoF (36) with every rotor saturated in
[0, xi_max^2] (``_equations.eq6_accel_plant``).

numba's on-disk cache keys on this file's stamp only, not on ``_equations``: a change of the
equations must come with a change here, or a stale cache keeps the old kernels (last: the
external acceleration ``P_AX_EXT`` / ``P_AY_EXT``, parameter vector of ``N_PARAMS`` = 18).
"""
from __future__ import annotations

import numpy as np

from . import _equations as eq

from isac_common.accel import AVAILABLE, jit_cached, numba

__all__ = ['AVAILABLE', 'rhs_into', 'jac_into', 'rk4_step', 'rk4_held', 'rk4_rollout', 'rk4_rollout_sens',
           'f_batch', 'jac_batch', 'lambda_scalar', 'trim_scalar']

if AVAILABLE:
    _jit = jit_cached

    # The equation functions are register_jitable: calling them here compiles the same source.
    _eq3_accel = eq.eq3_accel
    _eq3_partials = eq.eq3_partials
    _eq6_accel = eq.eq6_accel
    _eq6_partials = eq.eq6_partials
    _eq6_lambda = eq.eq6_lambda
    _eq6_accel_plant = eq.eq6_accel_plant
    _eq6_trim_attitude = eq.eq6_trim_attitude
    _eq6_rotor_sq = eq.eq6_rotor_sq
    _P_XI_SQ_MAX = eq.P_XI_SQ_MAX

    @_jit
    def lambda_scalar(roll, pitch, u1, u2, u3, p):
        """Lambda of (18) for scalars (the tracker's gyroscopic compensation, ~20x faster than
        evaluating the numpy form on Python floats)."""
        return _eq6_lambda(roll, pitch, u1, u2, u3, p)

    @_jit
    def trim_scalar(ax, ay, vx, vy, yaw, bmax, p):
        """The inversion ``_equations.eq6_trim_attitude`` for scalars (the controller's inner call)."""
        return _eq6_trim_attitude(ax, ay, vx, vy, yaw, bmax, p)

    # The tables of _equations as index arrays: kinematic rows (row, state), acceleration rows, and
    # the sparsity of A = dh/dx and B = dh/du (matrix, row, col), as in the numpy API.
    _KIN3 = np.array(eq.EQ3_KIN, dtype=np.int64)
    _KIN6 = np.array(eq.EQ6_KIN, dtype=np.int64)
    _ACC3 = np.array(eq.EQ3_ACC_ROWS, dtype=np.int64)
    _ACC6 = np.array(eq.EQ6_ACC_ROWS, dtype=np.int64)
    _JAC3 = np.array(eq.EQ3_JAC, dtype=np.int64)
    _JAC6 = np.array(eq.EQ6_JAC, dtype=np.int64)
    _NJAC_MAX = max(len(eq.EQ3_JAC), len(eq.EQ6_JAC))

    @_jit
    def _scatter_rhs(x, a, kin, rows, out):
        """out = h(x, u) from the accelerations ``a``: the kinematic rows copy the state's rates."""
        for e in range(kin.shape[0]):
            out[kin[e, 0]] = x[kin[e, 1]]
        for e in range(rows.shape[0]):
            out[rows[e]] = a[e]

    @_jit
    def rhs_into(mid, x, u, p, out):
        """out = h(x, u) for one state (eq. 13 if mid == 0, eq. 36 if 1, the saturated plant if 2)."""
        if mid == 0:
            _scatter_rhs(x, _eq3_accel(x[2], x[3], u[0], u[1], p), _KIN3, _ACC3, out)
        elif mid == 1:
            _scatter_rhs(x, _eq6_accel(x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], u[0], u[1], u[2], p),
                         _KIN6, _ACC6, out)
        else:
            _scatter_rhs(x, _eq6_accel_plant(x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], u[0], u[1], u[2], p),
                         _KIN6, _ACC6, out)

    @_jit
    def _partials_into(mid, x, u, p, vals):
        """The non-trivial partials (ordered as the EQ*_JAC table) into ``vals``."""
        if mid == 0:
            d = _eq3_partials(x[2], x[3], u[0], u[1], p)
            for k in range(len(d)):
                vals[k] = d[k]
        else:
            d = _eq6_partials(x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], u[0], u[1], u[2], p)
            for k in range(len(d)):
                vals[k] = d[k]

    @_jit
    def jac_into(mid, x, u, p, A, B):
        """A = dh/dx, B = dh/du for one state (overwrites A and B)."""
        kin = _KIN3 if mid == 0 else _KIN6
        jac = _JAC3 if mid == 0 else _JAC6
        vals = np.empty(_NJAC_MAX)
        _partials_into(mid, x, u, p, vals)
        A[:, :] = 0.0
        B[:, :] = 0.0
        for e in range(kin.shape[0]):
            A[kin[e, 0], kin[e, 1]] = 1.0
        for e in range(jac.shape[0]):
            if jac[e, 0] == 0:
                A[jac[e, 1], jac[e, 2]] = vals[e]
            else:
                B[jac[e, 1], jac[e, 2]] = vals[e]

    @_jit
    def _rk4_core(mid, x, u, h, p, dist, xn, k, xt):
        """Classical RK4 step x -> xn with u held constant; ``dist`` is added to xdot (plant forces).
        ``k`` (4 x n) holds the stages k1..k4, ``xt`` (n) the stage point: scratch space the caller
        allocates once (``_stages``)."""
        n = x.shape[0]
        for st in range(4):
            if st == 0:
                for i in range(n):
                    xt[i] = x[i]
            else:
                c = 1.0 if st == 3 else 0.5
                for i in range(n):
                    xt[i] = x[i] + c * h * k[st - 1, i]
            rhs_into(mid, xt, u, p, k[st])
            for i in range(n):
                k[st, i] += dist[i]
        for i in range(n):
            xn[i] = x[i] + (h / 6.0) * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])

    @_jit
    def _stages(n):
        """Scratch space of one RK4 step: the four stages and the stage point."""
        return np.empty((4, n)), np.empty(n)

    @_jit
    def rk4_step(mid, x, u, h, p, dist, xn):
        """One RK4 step (eq. 40 over one integration step); writes xn."""
        k, xt = _stages(x.shape[0])
        _rk4_core(mid, x, u, h, p, dist, xn, k, xt)

    @_jit
    def rk4_held(mid, x, u, h, n, p, dist, clamped):
        """n RK4 steps of h from x (updated in place) with u and the extra xdot ``dist`` held
        (zero-order hold over a control period).  For 6-DoF models, clamped[i] += 1 (i < 4) for each
        step at whose start rotor i's demanded xi_i^2 lies outside [0, xi_max^2], clamped[4] += 1 if
        any rotor's does (time in saturation = count * h)."""
        m = x.shape[0]
        k, xt = _stages(m)
        xn = np.empty(m)
        hi = p[_P_XI_SQ_MAX]
        for _ in range(n):
            if mid != 0:
                s = _eq6_rotor_sq(x[4], x[5], u[0], u[1], u[2], p)
                hit = False
                for i in range(4):
                    if s[i] < 0.0 or s[i] > hi:
                        clamped[i] += 1
                        hit = True
                if hit:
                    clamped[4] += 1
            _rk4_core(mid, x, u, h, p, dist, xn, k, xt)
            for i in range(m):
                x[i] = xn[i]

    @_jit
    def rk4_rollout(mid, x0, controls, K, h, p, xs):
        """RK4 over piecewise-constant controls (39)-(40): xs[0] = x0, K steps of h per slot."""
        n = x0.shape[0]
        k, xt = _stages(n)
        dist = np.zeros(n)
        xs[0, :] = x0
        s = 0
        for j in range(controls.shape[0]):
            u = controls[j]
            for _ in range(K):
                _rk4_core(mid, xs[s], u, h, p, dist, xs[s + 1], k, xt)
                s += 1

    @_jit
    def rk4_rollout_sens(mid, x0, controls, K, h, p, xs, Ad, Bd):
        """RK4 rollout plus the exact Jacobians of each discrete step (chain rule through the stages).

        With x_{k+1} = x_k + h/6 (k1 + 2 k2 + 2 k3 + k4), k_i = h(x_k + c_i h k_{i-1}, u):
        dk_i/dx = A_i (I + c_i h dk_{i-1}/dx), dk_i/du = c_i h A_i dk_{i-1}/du + B_i.
        The products only visit the structural non-zeros of A_i (29 of 100 for the 6-DoF model).
        """
        n = x0.shape[0]
        nu = controls.shape[1]
        kin = _KIN3 if mid == 0 else _KIN6
        jac = _JAC3 if mid == 0 else _JAC6
        nkin = kin.shape[0]
        njac = jac.shape[0]
        vals = np.empty(_NJAC_MAX)
        k, xt = _stages(n)
        Dx = np.empty((n, n))   # d k_i / d x_k (current stage)
        Du = np.empty((n, nu))
        Px = np.empty((n, n))   # previous stage
        Pu = np.empty((n, nu))
        xs[0, :] = x0
        s = 0
        cs = (0.0, 0.5, 0.5, 1.0)
        ws = (1.0, 2.0, 2.0, 1.0)
        for j in range(controls.shape[0]):
            u = controls[j]
            for _ in range(K):
                x = xs[s]
                A_out = Ad[s]
                B_out = Bd[s]
                A_out[:, :] = 0.0     # accumulates sum_i w_i dk_i/dx; scaled and + I at the end
                B_out[:, :] = 0.0
                for st in range(4):
                    kk = k[st]
                    if st == 0:
                        for i in range(n):
                            xt[i] = x[i]
                    else:
                        for i in range(n):
                            xt[i] = x[i] + cs[st] * h * k[st - 1, i]
                    rhs_into(mid, xt, u, p, kk)
                    _partials_into(mid, xt, u, p, vals)
                    ch = cs[st] * h
                    Dx[:, :] = 0.0
                    Du[:, :] = 0.0
                    # kinematic rows: A[r, c] = 1
                    for e in range(nkin):
                        r = kin[e, 0]
                        c = kin[e, 1]
                        Dx[r, c] += 1.0
                        if st > 0:
                            for q in range(n):
                                Dx[r, q] += ch * Px[c, q]
                            for q in range(nu):
                                Du[r, q] += ch * Pu[c, q]
                    for e in range(njac):
                        a = vals[e]
                        r = jac[e, 1]
                        c = jac[e, 2]
                        if jac[e, 0] == 1:
                            Du[r, c] += a
                        else:
                            Dx[r, c] += a
                            if st > 0:
                                ac = a * ch
                                for q in range(n):
                                    Dx[r, q] += ac * Px[c, q]
                                for q in range(nu):
                                    Du[r, q] += ac * Pu[c, q]
                    w = ws[st]
                    for r in range(n):
                        for c in range(n):
                            A_out[r, c] += w * Dx[r, c]
                        for c in range(nu):
                            B_out[r, c] += w * Du[r, c]
                    Px, Dx = Dx, Px
                    Pu, Du = Du, Pu
                xn = xs[s + 1]
                for i in range(n):
                    xn[i] = x[i] + (h / 6.0) * (k[0, i] + 2.0 * k[1, i] + 2.0 * k[2, i] + k[3, i])
                for r in range(n):
                    for c in range(n):
                        A_out[r, c] *= h / 6.0
                    A_out[r, r] += 1.0
                    for c in range(nu):
                        B_out[r, c] *= h / 6.0
                s += 1

    @_jit
    def f_batch(mid, X, U, p, out):
        """out[i] = h(X[i], U[i]) for flattened batches."""
        for i in range(X.shape[0]):
            rhs_into(mid, X[i], U[i], p, out[i])

    @_jit
    def jac_batch(mid, X, U, p, A, B):
        for i in range(X.shape[0]):
            jac_into(mid, X[i], U[i], p, A[i], B[i])
else:  # pragma: no cover
    rhs_into = jac_into = rk4_step = rk4_held = rk4_rollout = rk4_rollout_sens = f_batch = jac_batch = None
    lambda_scalar = trim_scalar = None
