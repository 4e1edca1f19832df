"""Algorithm 2 (exact penalty loop) with Algorithm 3 (one SQP solve of (P2.7)_{vartheta,varsigma})
and the final polishing step.

Solver: scipy SLSQP.  (P2.7)_{vartheta,varsigma} has only box constraints (41), (46) and a smooth
objective with an exact gradient, and the polishing step adds a few hundred smooth inequalities; SLSQP
handles both in one dense SQP with a BFGS Hessian at a cost that is negligible next to the rollout
(n = P nu + 1 <= 181 variables), while trust-constr's interior-point loop needed several times more
function evaluations in our trials and has no warm start of its multipliers either.

Polishing (documented deviation from the paper): when Algorithm 2 ends with a plan that fails the
acceptance test (:mod:`isac_planner.acceptance`: the controls re-integrated with a finer step, every
constraint at every fine point) - or always, with ``polish='always'`` - the rate objective Q is
minimised by SLSQP with the terminal condition (38e) as |p(T) - p_F| <= ``polish_terminal_m`` and
the path constraints (38b)/(38c) and the rotor envelope as explicit inequalities on a working set of
grid points (per slot and target the worst grid point below ``working_set_gain`` relative margin,
per slot the fastest grid point above (1 - ``working_set_speed``) V_max, per slot, rotor and side
the extreme xi_i^2 within ``working_set_rotor`` hover units of its bound), refined until the
acceptance test passes or a round stops lowering the violation.  Its Jacobians come from the
forward sensitivities (61).  A plan that still fails says so in its message.
"""
from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Optional

import numpy as np
from scipy.optimize import minimize

from uav_dynamics_sim import vehicle_models

from ._sens import forward_sensitivities
from .acceptance import Acceptance, accept
from .options import PenaltyOptions, PlannerOptions
from .trajectory import Evaluation, TrajectoryProblem


class ControlScaler:
    """Maps physical controls (P, nu) to O(1) NLP variables and gives the box (41).

    ``u_lo``, ``u_hi``: the box the planner plans in (a model's tilt control, P1's chi: <= the
    planning envelope's ``chi_hi``); ``box_lo``, ``box_hi``: the physical box (41) the acceptance
    test checks.  A model of the plant's state (6-DoF) is scaled by ``six_dof_control_scale``, any
    other by its spec's ``control_scale``; a control unbounded in the model (an angle: P1's
    heading delta) is boxed in +-``three_dof_delta_box``."""

    def __init__(self, model: Any, opts: PlannerOptions, P: int) -> None:
        self.P, self.nu = P, model.nu
        spec = vehicle_models.spec_of(model)
        if spec.plant_state:
            self.scale = np.asarray(opts.six_dof_control_scale, dtype=float)
            lo, hi = np.asarray(model.control_lower), np.asarray(model.control_upper)
            self.box_lo, self.box_hi = lo, hi
        else:
            self.scale = np.asarray(spec.control_scale(model), dtype=float)
            box = opts.three_dof_delta_box
            lo = np.where(np.isinf(model.control_lower), -box, model.control_lower).astype(float)
            self.box_lo, self.box_hi = lo, np.where(np.isinf(model.control_upper), box, model.control_upper).astype(float)
            hi = self.box_hi.copy()
            if spec.tilt_control is not None:
                hi[spec.tilt_control] = opts.envelope(model.params).chi_hi
        self.lo = np.tile(lo / self.scale, P)
        self.hi = np.tile(hi / self.scale, P)
        self.u_lo, self.u_hi = lo, hi

    def to_z(self, u: np.ndarray) -> np.ndarray:
        return (np.asarray(u, dtype=float) / self.scale).ravel()

    def to_u(self, z: np.ndarray) -> np.ndarray:
        return np.asarray(z[:self.P * self.nu], dtype=float).reshape(self.P, self.nu) * self.scale

    def clip_u(self, u: np.ndarray) -> np.ndarray:
        return np.clip(u, self.u_lo, self.u_hi)

    def bounds(self, with_varsigma: Optional[tuple] = None) -> list:
        b = list(zip(self.lo, self.hi))
        if with_varsigma is not None:
            b.append(with_varsigma)
        return b


def check_plan(prob: TrajectoryProblem, u: np.ndarray, opts: PlannerOptions, scaler: ControlScaler,
               slot_info: Optional[list] = None) -> Acceptance:
    """The acceptance test of a plan (Algorithm 2 step 6): :func:`isac_planner.acceptance.accept`
    on the finer re-integration, with the physical box (41) of ``scaler`` (not the planning one)."""
    return accept(prob, u, opts, scaler.box_lo, scaler.box_hi, slot_info)


@dataclass
class TrajectorySolution:
    """Result of :func:`solve_trajectory` (Algorithm 2 + optional polishing)."""

    controls: np.ndarray
    avg_rate: float
    feasible: bool
    check: Acceptance
    mu: float
    varsigma: float
    penalty_rounds: int
    sqp_iterations: int
    polished: bool
    message: str
    timings: dict = field(default_factory=dict)


Progress = Callable[..., None]


def algorithm3(prob: TrajectoryProblem, scaler: ControlScaler, u: np.ndarray, varsigma: float, mu: float,
               pen: PenaltyOptions, opts: PlannerOptions,
               on_iter: Optional[Callable[[np.ndarray, float], None]] = None) -> tuple[np.ndarray, float, int, str]:
    """Algorithm 3: one SLSQP solve of (P2.7)_{vartheta,varsigma} from (vartheta^(o), varsigma^(o)).

    Steps 1-3 (controls (39), states (40), gradients of Q_mu) are inside the objective callbacks;
    step 4 is the SLSQP call.  Returns (vartheta^(o+1), varsigma^(o+1), iterations, message).

    The value and the gradient are separate callbacks: SLSQP asks for the value at every trial
    point of its line search and for the gradient only at the accepted ones (measured on a paper
    P1 window, 10 iterations: 32 values, 11 gradients), and a value alone needs neither the
    rollout's sensitivities nor the channel's gradients (:meth:`TrajectoryProblem.penalized_value`,
    the same number as :meth:`TrajectoryProblem.penalized`'s, so SLSQP's path is unchanged).
    """
    def fun(z: np.ndarray) -> float:
        return prob.penalized_value(scaler.to_u(z), float(z[-1]), mu, pen)

    def jac(z: np.ndarray) -> np.ndarray:
        _, gu, gvs, _ = prob.penalized(scaler.to_u(z), float(z[-1]), mu, pen)
        g = np.empty_like(z)
        g[:-1] = (gu * scaler.scale).ravel()
        g[-1] = gvs
        return g

    z0 = np.concatenate([scaler.to_z(scaler.clip_u(u)), [np.clip(varsigma, pen.varsigma_floor, pen.varsigma_max)]])
    cb = None
    if on_iter is not None:
        def cb(zk: np.ndarray) -> None:
            on_iter(scaler.to_u(zk), float(zk[-1]))
    with warnings.catch_warnings():
        warnings.simplefilter('ignore')
        res = minimize(fun, z0, jac=jac, method='SLSQP',
                       bounds=scaler.bounds((pen.varsigma_floor, pen.varsigma_max)),
                       options=dict(maxiter=opts.sqp_maxiter, ftol=opts.sqp_ftol), callback=cb)
    z = res.x
    # SLSQP may return its last iterate when the line search fails: keep the better of start / end
    f_end = fun(z)
    f_start = fun(z0)
    if not np.isfinite(f_end) or f_end > f_start:
        z = z0
    return scaler.to_u(z), float(z[-1]), int(res.nit), str(res.message)


def _working_set(prob: TrajectoryProblem, ev: Evaluation, opts: PlannerOptions,
                 gain_set: set, speed_set: set, rotor_set: set, tilt_set: set) -> None:
    """Add the worst grid point per (slot, target) / per slot / per (slot, rotor, side) / per slot
    (the planning tilt limit, as the mean xi_i^2) that is near or beyond its bound."""
    P, K1 = prob.P, prob.K + 1
    ratio = np.where(prob.tmask[None, :], ev.gains / prob.th, np.inf).reshape(P, K1, -1)
    kmin = np.argmin(ratio, axis=1)                        # (P, J)
    rmin = np.take_along_axis(ratio, kmin[:, None, :], axis=1)[:, 0, :]
    for n, j in zip(*np.nonzero(rmin < 1.0 + opts.working_set_gain)):
        k = int(kmin[n, j])
        if n == 0 and k == 0:
            continue   # x_0 is fixed: not controllable
        gain_set.add((n * K1 + k, int(j)))
    s = np.sqrt(np.sum(ev.x[:, 2:4] ** 2, axis=1))
    K = prob.K
    for n in range(P):
        seg = s[n * K + 1:(n + 1) * K + 1]
        k = int(np.argmax(seg))
        if seg[k] > (1.0 - opts.working_set_speed) * prob.vmax:
            speed_set.add(n * K + 1 + k)
    if prob.rotor:
        band = opts.working_set_rotor * prob.s_h
        r = ev.rotor_sq.reshape(P, K1, 4)
        khi, klo = np.argmax(r, axis=1), np.argmin(r, axis=1)          # (P, 4)
        for n in range(P):
            for i in range(4):
                if r[n, khi[n, i], i] > prob.s_hi - band:
                    rotor_set.add((n * K1 + int(khi[n, i]), i, 1))
                if r[n, klo[n, i], i] < prob.s_lo + band:
                    rotor_set.add((n * K1 + int(klo[n, i]), i, -1))
        if prob.mean_hi is not None:
            m = r.mean(axis=2)                                              # (P, K1)
            kt = np.argmax(m, axis=1)
            for n in range(P):
                if m[n, kt[n]] > prob.mean_hi - band:
                    tilt_set.add(n * K1 + int(kt[n]))


class _Stalled(Exception):
    """Raised from the SLSQP callback when the working-set violation stopped falling."""


def polish(prob: TrajectoryProblem, scaler: ControlScaler, u: np.ndarray, opts: PlannerOptions,
           on_iter: Optional[Callable[[np.ndarray, int], None]] = None,
           slot_info: Optional[list] = None) -> tuple[np.ndarray, int, str]:
    """Minimise Q with (38b), (38c), (38e) and the rotor envelope as explicit SLSQP constraints on a
    refined working set.

    Stops (documented, to not spin on a hopeless iterate): an SLSQP run ends when the working set's
    largest violation has not fallen below its best value for ``polish_stall_iterations`` iterations
    (the best iterate so far is kept); the rounds end when a round did not lower the acceptance
    test's ``max_violation`` (or the plan passes it).
    """
    gain_set: set = set()
    speed_set: set = set()
    rotor_set: set = set()
    tilt_set: set = set()
    u = scaler.clip_u(u)
    chk_u = check_plan(prob, u, opts, scaler, slot_info)
    n_it = 0
    msgs: list[str] = []
    r2 = opts.polish_terminal_m ** 2
    sens_cache: dict = {}
    nrows = 6 if prob.rotor else 4

    def sens(ev: Evaluation) -> np.ndarray:
        key = ev.controls.tobytes()
        if key not in sens_cache:
            sens_cache.clear()
            sens_cache[key] = forward_sensitivities(ev.ro.A_k, ev.ro.B_k, ev.ro.slot_of_step, prob.P, nrows)
        return sens_cache[key]

    zscale = np.tile(scaler.scale, prob.P)
    nu = prob.model.nu
    for rnd in range(opts.polish_rounds):
        ev = prob.evaluate(u)
        _working_set(prob, ev, opts, gain_set, speed_set, rotor_set, tilt_set)
        gl = sorted(gain_set)
        gk = np.array([g[0] for g in gl], dtype=int)
        gj = np.array([g[1] for g in gl], dtype=int)
        sk = np.array(sorted(speed_set), dtype=int)
        rl = sorted(rotor_set)
        rk = np.array([q[0] for q in rl], dtype=int)
        ri = np.array([q[1] for q in rl], dtype=int)
        rs = np.array([q[2] for q in rl], dtype=float)
        tk = np.array(sorted(tilt_set), dtype=int)

        def fun(z):
            f, g = prob.objective(scaler.to_u(z))
            return f, (g * scaler.scale).ravel()

        def cons(z):
            e = prob.evaluate(scaler.to_u(z))
            out = [np.array([1.0 - np.sum((e.x[-1, :2] - prob.goal) ** 2) / r2])]
            if len(sk):
                out.append(1.0 - np.sum(e.x[sk, 2:4] ** 2, axis=1) / prob.vmax ** 2 - opts.polish_speed_margin)
            if len(gk):
                out.append(e.gains[gk, gj] / prob.th[gj] - 1.0 - prob.gain_margin)
            if len(rk):
                sv = e.rotor_sq[rk, ri]
                out.append(np.where(rs > 0, prob.s_hi - sv, sv - prob.s_lo) / prob.s_h)
            if len(tk):
                out.append((prob.mean_hi - np.mean(e.rotor_sq[tk], axis=1)) / prob.s_h)
            return np.concatenate(out)

        def cons_jac(z):
            e = prob.evaluate(scaler.to_u(z))
            S = sens(e)                                    # (N+1, nrows, P nu)
            rows = [(-2.0 / r2 * (e.x[-1, :2] - prob.goal) @ S[-1, 0:2])[None, :]]
            if len(sk):
                v = e.x[sk, 2:4]
                rows.append(-2.0 / prob.vmax ** 2 * np.einsum('kd,kdc->kc', v, S[sk, 2:4]))
            if len(gk):
                gidx = prob.idx[gk]
                dg = e.dgains[gk, gj] / prob.th[gj][:, None]          # (m, 2)
                rows.append(np.einsum('kd,kdc->kc', dg, S[gidx, 0:2]))
            if len(rk):
                gidx = prob.idx[rk]
                J = np.einsum('kd,kdc->kc', e.rotor_dx[rk], S[gidx, 4:6])
                slot = prob.slot_of_point[rk]
                for q in range(len(rk)):       # direct dependence on the slot's own control
                    J[q, slot[q] * nu:(slot[q] + 1) * nu] += prob.rotor_du[ri[q]]
                rows.append(rs[:, None] * -J / prob.s_h)
            if len(tk):      # the mean xi_i^2 depends on (roll, pitch) alone (trajectory.py)
                rows.append(-np.einsum('kd,kdc->kc', e.rotor_dx[tk], S[prob.idx[tk], 4:6]) / prob.s_h)
            return np.vstack(rows) * zscale[None, :]

        track = dict(best=np.inf, best_z=None, since=0, it=0)

        def cb(zk):
            track['it'] += 1
            v = float(max(0.0, -np.min(cons(zk))))
            if v < track['best'] * (1.0 - 1e-3) or track['best_z'] is None:
                track.update(best=v, best_z=zk.copy(), since=0)
            else:
                track['since'] += 1
            if on_iter is not None:
                on_iter(scaler.to_u(zk), rnd)
            if track['since'] >= opts.polish_stall_iterations and track['best'] > 0:
                raise _Stalled

        z_start = scaler.to_z(u)
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            try:
                res = minimize(fun, z_start, jac=True, method='SLSQP', bounds=scaler.bounds(),
                               constraints=[dict(type='ineq', fun=cons, jac=cons_jac)],
                               options=dict(maxiter=opts.polish_maxiter, ftol=1e-10), callback=cb)
                z_end, m = res.x, str(res.message)
            except _Stalled:
                z_end, m = track['best_z'], (f'stopped after {track["it"]} iterations: working-set violation '
                                             f'{track["best"]:.3g} stopped falling')
        n_it += track['it']
        msgs.append(f'polish round {rnd + 1}: {m}')
        u_new = scaler.clip_u(scaler.to_u(z_end))
        chk_new = check_plan(prob, u_new, opts, scaler, slot_info)
        improved = np.isfinite(chk_new.max_violation) and chk_new.max_violation < chk_u.max_violation
        # accept the new point if it passes, or is no further from feasibility than the old one
        if chk_new.ok or (np.isfinite(chk_new.max_violation) and chk_new.max_violation <= chk_u.max_violation):
            u, chk_u = u_new, chk_new
        if chk_u.ok:
            break   # the full acceptance test passed: the working set was sufficient
        if not improved:
            msgs.append(f'polish stopped: round {rnd + 1} did not lower the violation '
                        f'({chk_u.max_violation:.3g})')
            break
    return u, n_it, '; '.join(msgs)


def solve_trajectory(prob: TrajectoryProblem, u0: np.ndarray, opts: PlannerOptions,
                     progress: Optional[Progress] = None, slot_info: Optional[list] = None) -> TrajectorySolution:
    """Algorithm 2: exact penalty loop mu <- 10 mu over Algorithm 3, feasibility check, parameter
    adjustment (step 9), then polishing when needed.  ``progress(phase, inner, u, mu, check_or_None)``."""
    t0 = time.perf_counter()
    scaler = ControlScaler(prob.model, opts, prob.P)
    pen = prob.penalty
    mu, vs = pen.mu0, pen.varsigma0
    u = scaler.clip_u(np.asarray(u0, dtype=float))
    total_it = 0
    inner = 0
    rounds = 0
    adjustments = 0
    msgs: list[str] = []

    def on_iter(uu, vv):
        nonlocal inner
        inner += 1
        if progress is not None:
            progress('trajectory', inner, uu, mu, None)

    while True:
        r_before = prob.evaluate(u, sensitivities=False).avg_rate
        u, vs, nit, m = algorithm3(prob, scaler, u, vs, mu, pen, opts, on_iter)          # step 1
        total_it += nit
        rounds += 1
        r_after = prob.evaluate(u, sensitivities=False).avg_rate
        # Early exit from the mu loop (our addition): the plan already passes the acceptance test, is
        # inside the planning envelope (the relaxation varsigma^epsilon O of (44) lets it out by up to
        # 1e-2 xi_h^2 at varsigma = 0.1: measured 0.2 deg above the tilt limit on the quick P2 plan) and
        # the round changed R_ave by less than penalty_rate_tol (relative): more rounds only shrink varsigma.
        settled = (rounds >= 2 and abs(r_after - r_before) <= opts.penalty_rate_tol * max(abs(r_after), 1e-12)
                   and prob.envelope_excess(u) <= 0.0 and check_plan(prob, u, opts, scaler, slot_info).ok)
        if (not settled and vs > pen.varsigma_min and mu < pen.mu_max
                and rounds < pen.max_penalty_rounds):                                       # step 2
            mu *= pen.mu_growth                                                            # step 3
            continue
        vs = max(vs, pen.varsigma_min) if vs > pen.varsigma_min else pen.varsigma_min      # step 5
        chk = check_plan(prob, u, opts, scaler, slot_info)                                           # step 6
        if chk.ok or adjustments >= pen.max_adjustments:
            break
        # step 9: adjust kappa, epsilon (stronger penalty, tighter relaxation), mu <- 10 mu, varsigma <- 0.1 varsigma
        adjustments += 1
        pen = replace(pen, kappa=pen.kappa * pen.kappa_growth, epsilon=pen.epsilon * pen.epsilon_growth)
        mu = min(mu * pen.mu_growth, pen.mu_max)
        vs = max(0.1 * vs, pen.varsigma_floor * 10)
        rounds = 0
        msgs.append(f'penalty adjusted (kappa={pen.kappa:.3g}, epsilon={pen.epsilon:.3g}) after: {chk.message}')
    t_pen = time.perf_counter() - t0
    polished = False
    if opts.polish == 'always' or (opts.polish == 'auto' and not chk.ok):
        if not chk.ok:
            msgs.append(f'exact penalty ended infeasible ({chk.message}); polished with explicit constraints')
        else:
            msgs.append('polished with explicit constraints')

        def on_pol(uu, rnd):
            nonlocal inner
            inner += 1
            if progress is not None:
                progress('polish', inner, uu, mu, None)
        u_pol, nit, m = polish(prob, scaler, u, opts, on_pol, slot_info)
        msgs.append(m)
        total_it += nit
        chk_pol = check_plan(prob, u_pol, opts, scaler, slot_info)
        rate_pol = prob.evaluate(u_pol, sensitivities=False).avg_rate
        rate_old = prob.evaluate(u, sensitivities=False).avg_rate
        if chk_pol.ok and (not chk.ok or rate_pol >= rate_old):
            u, chk, polished = u_pol, chk_pol, True
        elif not chk.ok and np.isfinite(chk_pol.max_violation) and chk_pol.max_violation < chk.max_violation:
            u, chk, polished = u_pol, chk_pol, True
        else:
            msgs.append('polished plan not better: kept the penalty solution')
    timings = dict(penalty_s=t_pen, polish_s=time.perf_counter() - t0 - t_pen)
    if not chk.ok:
        msgs.append(f'INFEASIBLE: {chk.message}')
    return TrajectorySolution(controls=u, avg_rate=prob.evaluate(u, sensitivities=False).avg_rate,
                              feasible=chk.ok, check=chk, mu=mu, varsigma=vs, penalty_rounds=rounds,
                              sqp_iterations=total_it, polished=polished,
                              message='; '.join(msgs) or 'feasible', timings=timings)
