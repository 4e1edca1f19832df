"""P0: the model-free benchmark of Lyu, Zhu, Xu (TWC 2023), the paper's [15].

Variables: the waypoints q_0 .. q_P at the slot boundaries tau_0 .. tau_P, with q_0 = p_I (22c) and
q_P = p_F (22d) fixed.  Constraints: the speed bound (22b) as |q_{n+1} - q_n| <= V_max T/P, and the
sensing threshold (22a) at every waypoint (q_n with slot n's beams, q_P with the last slot's).
No vehicle model: the flown path is piecewise linear, velocity piecewise constant, acceleration zero
inside slots and an impulse (Delta v / dt, reported on the grid point of the boundary) at each
boundary - which the plant cannot fly (paper Fig. 6).  The objective is the same time-average
weighted sum rate as for P1/P2 (trapezoid over the slot grid of the linear segments, slot beams
held), so R_ave is comparable across schemes; solved by SLSQP with exact gradients.  Alternates
with the same beamformer in the same Algorithm 1 loop (:mod:`isac_planner.algorithm1`), from the same initial path as P1 (the cubic Hermite curve
from p_I with the 3-DoF initial velocity to p_F, sampled at the slot boundaries), so that the
schemes differ in the model only; from the straight line p_I -> p_F the alternation stays in a
poor local optimum (R_ave 27.4 vs 33.3 for P1 on the paper scenario).
"""
from __future__ import annotations

import warnings
from typing import Any, Callable, Optional

import numpy as np
from scipy.optimize import minimize

from isac_beamformer import channel
from isac_common.scenario import Scenario
from isac_common.units import ratio_db

from . import PlotStyle, SchemeSpec

from ..algorithm1 import steps_per_slot
from ..initial import hermite_reference
from ..moving_users import planning_users, with_slot_users
from ..options import PlannerOptions
from ..results import ConstraintReport, FineTrajectory, PlanResult, ProgressCallback, status_and_message
from ..trajectory import stack_beams, trapezoid_weights


NAME = 'P0'


class P0Problem:
    """Waypoint problem for a fixed beam schedule; positions on the RK4-sized grid of each segment."""

    def __init__(self, scn: Scenario, beams: list, K: int) -> None:
        self.scn, self.P, self.K = scn, scn.num_slots, K
        self.Ts = scn.horizon_s / self.P
        self.W, self.Gd = stack_beams(beams)
        self.Wr = np.repeat(self.W, K + 1, axis=0)
        self.Gr = np.repeat(self.Gd, K + 1, axis=0)
        self.s = np.arange(K + 1) / K
        self.wq = np.tile(trapezoid_weights(K + 1, self.Ts / K), self.P)
        th = np.asarray(scn.gain_thresholds_w, float)
        self.tmask = th > 0
        self.th = np.where(self.tmask, th, 1.0)
        # beams used at waypoint q_n: slot n's, and the last slot's at q_P
        self.Wq = np.concatenate([self.W, self.W[-1:]])
        self.Gq = np.concatenate([self.Gd, self.Gd[-1:]])
        self.users = planning_users(scn)      # (P, M, 2) for users that move, else None

    def full(self, z: np.ndarray) -> np.ndarray:
        q = np.empty((self.P + 1, 2))
        q[0], q[-1] = self.scn.start, self.scn.goal
        q[1:-1] = z.reshape(-1, 2)
        return q

    def grid(self, q: np.ndarray) -> np.ndarray:
        """Slot-grid positions (P*(K+1), 2) on the linear segments."""
        a, b = q[:-1, None, :], q[1:, None, :]
        return ((1 - self.s)[None, :, None] * a + self.s[None, :, None] * b).reshape(-1, 2)

    def rate(self, z: np.ndarray) -> tuple[float, np.ndarray]:
        """R_ave and dR_ave/dz."""
        q = self.full(z)
        pos = self.grid(q)
        r, dr = self._weighted_sum_rate(pos)
        T = self.scn.horizon_s
        R = float(self.wq @ r) / T
        g = (self.wq / T)[:, None] * dr
        g = g.reshape(self.P, self.K + 1, 2)
        gq = np.zeros((self.P + 1, 2))
        gq[:-1] += np.einsum('k,nkd->nd', 1 - self.s, g)
        gq[1:] += np.einsum('k,nkd->nd', self.s, g)
        return R, gq[1:-1].ravel()

    def _weighted_sum_rate(self, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """sum_m rho_m R_m (11) and its gradient on the slot grids, slot n at slot n's users."""
        if self.users is None:
            return channel.weighted_sum_rate_and_gradient(pos, self.Wr, self.Gr, self.scn)
        r, dr = np.empty(len(pos)), np.empty((len(pos), 2))
        k1 = self.K + 1
        for n in range(self.P):
            sl = slice(n * k1, (n + 1) * k1)
            r[sl], dr[sl] = channel.weighted_sum_rate_and_gradient(pos[sl], self.Wr[sl], self.Gr[sl],
                                                                   with_slot_users(self.scn, self.users, n))
        return r, dr

    def cons(self, z: np.ndarray) -> np.ndarray:
        q = self.full(z)
        d = np.diff(q, axis=0)
        lim = self.scn.v_max * self.Ts
        speed = 1.0 - np.sum(d * d, axis=1) / lim ** 2
        gains = channel.beam_pattern_gains(q[1:], self.Wq[1:], self.Gq[1:], self.scn)
        sens = (gains / self.th - 1.0)[:, self.tmask].ravel()
        return np.concatenate([speed, sens])

    def cons_jac(self, z: np.ndarray) -> np.ndarray:
        q = self.full(z)
        P = self.P
        n = 2 * (P - 1)
        d = np.diff(q, axis=0)
        lim2 = (self.scn.v_max * self.Ts) ** 2
        Js = np.zeros((P, P + 1, 2))
        Js[np.arange(P), np.arange(P)] = 2 * d / lim2
        Js[np.arange(P), np.arange(1, P + 1)] = -2 * d / lim2
        Js = Js[:, 1:-1].reshape(P, n)
        _, dg = channel.beam_pattern_gains_and_gradients(q[1:], self.Wq[1:], self.Gq[1:], self.scn)
        dg = dg[:, self.tmask] / self.th[self.tmask][None, :, None]     # (P, J', 2)
        Jg = np.zeros((P, dg.shape[1], P + 1, 2))
        for i in range(P):
            Jg[i, :, i + 1] = dg[i]
        Jg = Jg[:, :, 1:-1].reshape(-1, n)
        return np.vstack([Js, Jg])


def _fine(q: np.ndarray, P: int, K: int, Ts: float) -> FineTrajectory:
    dt = Ts / K
    t = (np.arange(P * K + 1) / K) * Ts
    s = np.arange(K) / K
    pos = np.vstack([((1 - s)[None, :, None] * q[:-1, None] + s[None, :, None] * q[1:, None]).reshape(-1, 2),
                     q[-1:]])
    v_seg = np.diff(q, axis=0) / Ts
    vel = np.vstack([np.repeat(v_seg, K, axis=0), v_seg[-1:]])
    acc = np.zeros_like(vel)
    acc[np.arange(1, P) * K] = np.diff(v_seg, axis=0) / dt       # impulses at the boundaries
    return FineTrajectory(t=t, position=pos, velocity=vel, acceleration=acc, attitude=np.zeros((len(t), 3)))


class P0Scheme:
    """P0 for :func:`isac_planner.algorithm1.run`: the waypoints q_0 .. q_P as variables, the
    waypoint problem (SLSQP with exact gradients) as the trajectory step."""

    name = NAME
    gain_check = [0]        # (22a) holds at the waypoints: the slot's first grid point

    def __init__(self, scn: Scenario, opts: PlannerOptions) -> None:
        self.scn, self.opts = scn, opts
        self.P, self.K = scn.num_slots, steps_per_slot(scn)
        self.Ts = scn.slot_duration_s
        self.s = np.arange(self.K + 1) / self.K

    def initial(self) -> tuple[np.ndarray, str]:
        q = hermite_reference(self.scn, np.asarray(self.scn.initial_state_3dof[2:4], float),
                              np.arange(self.P + 1) * self.Ts)[0]
        return q, 'initial waypoints: the cubic Hermite curve from p_I (3-DoF initial velocity) to p_F'

    def beam_positions(self, q: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(q[:-1])

    def slot_grids(self, q: np.ndarray) -> np.ndarray:
        a, b = q[:-1, None, :], q[1:, None, :]
        return (1 - self.s)[None, :, None] * a + self.s[None, :, None] * b

    def problem(self, beams: list) -> P0Problem:
        return P0Problem(self.scn, beams, self.K)

    def evaluate(self, prob: P0Problem, q: np.ndarray) -> tuple[bool, float, float]:
        z = q[1:-1].ravel()
        c = prob.cons(z)
        return bool(c.min() >= -1e-9), prob.rate(z)[0], float(max(0.0, -c.min()))

    def step(self, prob: P0Problem, q: np.ndarray, progress: Callable[..., None], beams: list) -> tuple[np.ndarray, str]:
        it = [0]

        def cb(zk):
            it[0] += 1
            progress('trajectory', it[0], prob.rate(zk)[0], 0.0, float(max(0.0, -prob.cons(zk).min())))

        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            res = minimize(lambda z: tuple(-a for a in prob.rate(z)), q[1:-1].ravel(), jac=True, method='SLSQP',
                           constraints=[dict(type='ineq', fun=prob.cons, jac=prob.cons_jac)],
                           options=dict(maxiter=self.opts.p0_maxiter, ftol=1e-10), callback=cb)
        return prob.full(res.x), str(res.message)

    def result(self, out: Any, on_progress: Optional[ProgressCallback] = None) -> PlanResult:
        scn, opts, P, K, Ts = self.scn, self.opts, self.P, self.K, self.Ts
        best = out.best
        prob, q = best.prob, np.asarray(best.data)
        traj = _fine(q, P, K, Ts)
        # report: its own constraints (waypoints) and, for information, the gains on the whole flown grid
        gq = channel.beam_pattern_gains(q, prob.Wq, prob.Gq, scn)
        pos = prob.grid(q)
        gg = channel.beam_pattern_gains(pos, prob.Wr, prob.Gr, scn)
        ratio_w = float(np.min((gq / prob.th)[:, prob.tmask])) if np.any(prob.tmask) else np.inf
        ratio_g = (gg / prob.th)[:, prob.tmask]
        kk = int(np.argmin(ratio_g.min(axis=1)))
        seg_speed = float(np.max(np.linalg.norm(np.diff(q, axis=0), axis=1)) / Ts)
        rep = ConstraintReport(
            max_speed=seg_speed, v_max=scn.v_max, min_gain_margin_db=float(ratio_db(ratio_g.min(), 1.0)),
            min_gain_margin_rel=float(ratio_g.min() - 1),
            worst_gain_time_s=float((kk // (K + 1)) * Ts + (kk % (K + 1)) * Ts / K),
            terminal_error_m=float(np.linalg.norm(q[-1] - scn.goal)), control_bound_ratio=0.0,
            start_error_m=float(np.linalg.norm(q[0] - scn.start)),
            speed_ok=seg_speed <= scn.v_max * (1 + opts.speed_rel_tol), gain_ok=ratio_w >= 1 - opts.gain_rel_tol,
            terminal_ok=True, controls_ok=True, waypoint_min_gain_margin_db=float(ratio_db(ratio_w, 1.0)))
        status, msg = status_and_message(out.status, rep, out.nit, opts.max_outer_iterations, scheme_note=f'{self.name} ')
        if rep.min_gain_margin_rel < 0:
            msg += (f' (sensing (22a) holds at the waypoints only: {rep.min_gain_margin_db:.3g} dB between '
                    f'waypoints at t = {rep.worst_gain_time_s:.3f} s)')
        return PlanResult(status=status, success=rep.feasible, message=msg, nit=out.nit, scheme=self.name, model='none',
                          controls=np.zeros((P, 0)), slot_times=np.arange(P + 1) * Ts,
                          initial_state=np.concatenate([scn.start, traj.velocity[0]]), trajectory=traj,
                          beams=list(best.beams), avg_rate=float(best.rate), avg_rate_history=out.history,
                          timings=out.timings, constraints=rep, waypoints=q, info=dict(log=out.log, steps_per_slot=K))


SPEC = SchemeSpec(
    name=NAME, description='model-free benchmark [15]: waypoints, no vehicle model', model=None, initial_state=None,
    build=P0Scheme, replan=None,     # no model to replan with
    style=PlotStyle(colour='vermillion', marker='o', linestyle='-', label=NAME, draw_order=2))
