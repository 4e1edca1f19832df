"""Trajectory subproblem (P2.7) / (P1) for a fixed beam schedule: control parametrisation (39)-(41),
exact penalty (43)-(49) and its exact discrete gradient (Appendix C, (56)-(67)).

Vehicle envelope (our addition to (38), 6-DoF only): xi_min^2 <= xi_i^2 <= xi_max^2 for each rotor
at every slot-grid point with the slot's own control (both ends of each slot), xi_i^2 from (34)
and the lift (20) (``uav_dynamics_sim._equations.eq6_rotor_sq``).  It enters Gamma (44) as the
relative violations (xi_i^2 - xi_max^2 + m xi_h^2) / xi_h^2 and (xi_min^2 + m xi_h^2 - xi_i^2) / xi_h^2
(xi_h^2 the hover value per rotor, m = ``rotor_margin``: the planner keeps this far inside the
envelope so that the finer acceptance integration, between the grid points, stays inside too; the
sensing part likewise asks Theta_r >= (1 + ``gain_margin``) Theta^th).

Discretisation (the "discretised system" whose gradient is exact):
- controls vartheta^n piecewise constant on the P slots (39); RK4 with ``steps_per_slot`` = K steps per
  slot from ``uav_dynamics_sim.integrate`` (the plant's model code), x_0 = x^(38d);
- slot n's beams {w_m[tau_n]}, G_d[tau_n] are held over the whole slot; the rate integral of Q and
  the gain part of Gamma (44) use the trapezoid rule over that slot's K+1 grid points (the slot's end
  point with the slot's own beams); the speed part of (44) uses the trapezoid rule over the global grid
  (it does not depend on the beams).  Trapezoid weights are positive, so Gamma = 0 means the
  constraints hold at every integration grid point (up to the relaxation varsigma^epsilon O).
- relative violations: gain (Theta^th_j - Theta_r,j)/Theta^th_j, speed (|v| - V_max)/V_max; the
  terminal term Omega (45) is divided by ``terminal_scale_m``^2.

Q_mu = Q + varsigma^-kappa (Gamma + Omega) + mu varsigma^theta (43) with Q the negative average
weighted sum rate; the gradient w.r.t. vartheta is the discrete adjoint of :mod:`isac_planner._sens`
(equivalent to integrating (61) forward), w.r.t. varsigma analytic.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np

from isac_common.scenario import Scenario
from uav_dynamics_sim import vehicle_models
from uav_dynamics_sim.integrate import Rollout, rollout, rollout_with_sensitivities

from .moving_users import planning_users
from ._sens import adjoint_gradient
from .fast_channel import SlotChannel
from .options import PenaltyOptions, PlanningEnvelope


def stack_beams(beams: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """(W (P, M, N), Gd (P, N, N)) from per-slot results with ``.w``/``.gd`` (or (w, gd) pairs)."""
    ws, gs = [], []
    for b in beams:
        if isinstance(b, (tuple, list)):
            w, gd = b
        else:
            w, gd = b.w, b.gd
        ws.append(np.asarray(w, dtype=complex))
        gs.append(np.asarray(gd, dtype=complex))
    return np.stack(ws), np.stack(gs)


def trapezoid_weights(n_points: int, dt: float) -> np.ndarray:
    w = np.full(n_points, dt)
    w[0] = w[-1] = 0.5 * dt
    return w


@dataclass
class Evaluation:
    """Everything computed at one control vector (cached by :class:`TrajectoryProblem`)."""

    controls: np.ndarray
    ro: Rollout
    pos: np.ndarray           # (P*(K+1), 2) slot-grid positions
    rotor_sq: Optional[np.ndarray]   # (P*(K+1), 4) xi_i^2 on the slot grids with the slot's control (6-DoF)
    rotor_dx: Optional[np.ndarray]   # (P*(K+1), 2) d xi_i^2 / d (roll, pitch) (the same for every rotor)
    wsr: np.ndarray           # (P*(K+1),) weighted sum rate with the slot's beams
    dwsr: np.ndarray          # (P*(K+1), 2)
    gains: np.ndarray         # (P*(K+1), J) received beam-pattern gains (12)
    dgains: np.ndarray        # (P*(K+1), J, 2)
    avg_rate: float           # R_ave = -Q

    @property
    def x(self) -> np.ndarray:
        return self.ro.x


class TrajectoryProblem:
    """(P2.7)_{vartheta,varsigma} (or its 3-DoF twin for P1) for a given beam schedule.

    ``model``: ``uav_dynamics_sim.models.ThreeDofModel`` / ``SixDofModel``; ``beams``: P per-slot
    results (``.w`` (M, N), ``.gd`` (N, N)).  Controls are physical (P, nu) arrays throughout.
    """

    def __init__(self, scn: Scenario, model: Any, x0: np.ndarray, beams: Sequence[Any],
                 steps_per_slot: int, penalty: Optional[PenaltyOptions] = None,
                 rotor_margin: float = 0.0, gain_margin: float = 0.0,
                 envelope: Optional[PlanningEnvelope] = None, slot_users: Optional[np.ndarray] = None,
                 slot_user_weights: Optional[np.ndarray] = None) -> None:
        """``slot_users`` (P, M, 2): the users' positions in each slot (users that move); None: from
        the scenario (:func:`isac_planner.moving_users.planning_users`: its tracks, or its fixed users).
        ``slot_user_weights`` (P, M): rho_m per slot, 0 for a user absent there (users reported
        gone); None: the scenario's weights in every slot."""
        self.scn = scn
        self.model = model
        self.x0 = np.asarray(x0, dtype=float).copy()
        self.P = int(scn.num_slots)
        self.K = int(steps_per_slot)
        self.T = float(scn.horizon_s)
        self.Ts = self.T / self.P
        self.dt = self.Ts / self.K
        self.penalty = penalty or PenaltyOptions()
        self.beams = list(beams)     # the per-slot results (their .status says where (38c) is unreachable)
        W, Gd = stack_beams(beams)
        if W.shape[0] != self.P:
            raise ValueError(f'beams: expected {self.P} slots, got {W.shape[0]}')
        self.W, self.Gd = W, Gd
        # slot-grid sample indices into the global grid: slot n uses x_{nK} .. x_{(n+1)K}
        self.idx = (np.arange(self.P)[:, None] * self.K + np.arange(self.K + 1)[None, :]).ravel()
        self.Wr = np.repeat(W, self.K + 1, axis=0)
        self.Gr = np.repeat(Gd, self.K + 1, axis=0)
        # rates (11) / gains (12) on the slot grids: the compiled per-slot evaluation (checked against
        # isac_beamformer.channel on Wr, Gr in test_fast_channel); slot of each slot-grid point
        self.slot_of_point = np.repeat(np.arange(self.P), self.K + 1)
        self.slot_users = planning_users(scn) if slot_users is None else np.asarray(slot_users, dtype=float)
        self.channel = SlotChannel(scn, W, Gd, slot_users=self.slot_users, slot_user_weights=slot_user_weights)
        self.wq = np.tile(trapezoid_weights(self.K + 1, self.dt), self.P)        # slot grids
        self.wg = trapezoid_weights(self.P * self.K + 1, self.dt)                # global grid
        th = np.asarray(scn.gain_thresholds_w, dtype=float)
        self.tmask = th > 0
        self.th = np.where(self.tmask, th, 1.0)
        self.gain_margin = float(gain_margin)     # Gamma's sensing part asks Theta_r >= (1 + margin) Theta^th
        self.goal = np.asarray(scn.goal, dtype=float)
        self.vmax = float(scn.v_max)
        # rotor envelope (a model of the plant's state, 6-DoF): bounds on xi_i^2, the planning envelope's (``envelope``; None: the
        # physical one), tightened by rotor_margin hover units; the planning tilt limit as a bound
        # on the mean xi_i^2 (PlanningEnvelope), None when it does not bound
        self.rotor = vehicle_models.spec_of(model).plant_state
        vp = model.params
        self.envelope = envelope
        self.s_h = float(vp.hover_rotor_speed_squared)
        self.s_lo = float(vp.min_rotor_speed_squared) + rotor_margin * self.s_h
        s_top = float(vp.max_rotor_speed_squared) if envelope is None else min(envelope.rotor_hi, vp.max_rotor_speed_squared)
        self.s_hi = s_top - rotor_margin * self.s_h
        self.mean_hi: Optional[float] = None
        if self.rotor and envelope is not None and envelope.mean_rotor_hi < s_top:
            self.mean_hi = float(envelope.mean_rotor_hi) - rotor_margin * self.s_h
        self.rotor_du: Optional[np.ndarray] = None    # d xi^2 / du (4, nu), set by evaluate
        self._cache: dict = {}

    # ------------------------------------------------------------------ evaluation
    def evaluate(self, controls: np.ndarray, sensitivities: bool = True) -> Evaluation:
        """Roll out (40) and evaluate rates and gains on the slot grids (cached on the bytes of u)."""
        u = np.ascontiguousarray(controls, dtype=float).reshape(self.P, self.model.nu)
        key = (u.tobytes(), sensitivities)
        hit = self._cache.get(key)
        if hit is None and not sensitivities:
            hit = self._cache.get((u.tobytes(), True))
        if hit is not None:
            return hit
        fn = rollout_with_sensitivities if sensitivities else rollout
        ro = fn(self.model, self.x0, u, self.Ts, self.K)
        pos = ro.x[self.idx, :2]
        wsr, dwsr = self.channel.weighted_sum_rate_and_gradient(pos, self.slot_of_point)
        gains, dgains = self.channel.beam_pattern_gains_and_gradients(pos, self.slot_of_point)
        rsq = rdx = None
        if self.rotor:
            xs, us = ro.x[self.idx], u[self.slot_of_point]
            rsq, dx, self.rotor_du = self.model.rotor_speeds_squared_gradients(xs, us)
            rdx = dx[:, 0, 4:6].copy()
        ev = Evaluation(u.copy(), ro, pos, rsq, rdx, wsr, dwsr, gains, dgains, float(self.wq @ wsr) / self.T)
        if len(self._cache) > 8:
            self._cache.clear()
        self._cache[key] = ev
        return ev

    def evaluate_values(self, controls: np.ndarray) -> Evaluation:
        """As :meth:`evaluate` without any derivative: the rollout without sensitivities, rates and
        gains without their (x, y) gradients (``dwsr``, ``dgains``, ``rotor_dx`` None).  The same
        operations give the values, so they are bit-identical to :meth:`evaluate`'s.  For the
        value-only calls of SLSQP's line search (about two of every three of its evaluations)."""
        u = np.ascontiguousarray(controls, dtype=float).reshape(self.P, self.model.nu)
        b = u.tobytes()
        hit = self._cache.get((b, True)) or self._cache.get((b, False)) or self._cache.get((b, 'values'))
        if hit is not None:
            return hit
        ro = rollout(self.model, self.x0, u, self.Ts, self.K)
        pos = ro.x[self.idx, :2]
        wsr = self.channel.weighted_sum_rate(pos, self.slot_of_point)
        gains = self.channel.beam_pattern_gains(pos, self.slot_of_point)
        rsq = None
        if self.rotor:
            rsq = self.model.rotor_speeds_squared(ro.x[self.idx], u[self.slot_of_point])
        ev = Evaluation(u.copy(), ro, pos, rsq, None, wsr, None, gains, None, float(self.wq @ wsr) / self.T)
        if len(self._cache) > 8:
            self._cache.clear()
        self._cache[(b, 'values')] = ev
        return ev

    def _scatter_pos(self, gpos: np.ndarray) -> np.ndarray:
        """Accumulate slot-grid position gradients (P*(K+1), 2) onto the global grid (N+1, nx)."""
        gx = np.zeros((self.P * self.K + 1, self.model.nx))
        np.add.at(gx[:, 0], self.idx, gpos[:, 0])
        np.add.at(gx[:, 1], self.idx, gpos[:, 1])
        return gx

    def terms(self, ev: Evaluation, varsigma: float, pen: Optional[PenaltyOptions] = None,
              want_grad: bool = True) -> dict:
        """Q, Gamma (44), Omega (45) with explicit state gradients and dGamma/dvarsigma."""
        pen = pen or self.penalty
        c = varsigma ** pen.epsilon * pen.O
        dc = pen.epsilon * varsigma ** (pen.epsilon - 1.0) * pen.O
        # Q: negative time-average weighted sum rate
        Q = -ev.avg_rate
        # Gamma, gain part: relative violation per (grid point, target)
        r = (self.th * (1.0 + self.gain_margin) - ev.gains) / self.th
        hg = np.where(self.tmask[None, :], np.maximum(0.0, r - c), 0.0)
        Gam_g = float(self.wq @ np.sum(hg * hg, axis=1))
        # Gamma, speed part on the global grid
        v = ev.x[:, 2:4]
        s = np.sqrt(np.sum(v * v, axis=1))
        hv = np.maximum(0.0, (s - self.vmax) / self.vmax - c)
        Gam_v = float(self.wg @ (hv * hv))
        # Gamma, rotor envelope part on the slot grids (6-DoF)
        Gam_r, hr_sum, hr_diff = 0.0, 0.0, None
        if self.rotor:
            h_hi = np.maximum(0.0, (ev.rotor_sq - self.s_hi) / self.s_h - c)
            h_lo = np.maximum(0.0, (self.s_lo - ev.rotor_sq) / self.s_h - c)
            Gam_r = float(self.wq @ np.sum(h_hi * h_hi + h_lo * h_lo, axis=1))
            hr_sum = float(self.wq @ np.sum(h_hi + h_lo, axis=1))
            hr_diff = h_hi - h_lo
            if self.mean_hi is not None:     # planning tilt limit: mean xi_i^2 <= xi_h^2 / cos(t_max)
                h_t = np.maximum(0.0, (np.mean(ev.rotor_sq, axis=1) - self.mean_hi) / self.s_h - c)
                Gam_r += float(self.wq @ (h_t * h_t))
                hr_sum += float(self.wq @ h_t)
        e = ev.x[-1, :2] - self.goal
        L2 = pen.terminal_scale_m ** 2
        Om = float(e @ e) / L2
        out = dict(Q=Q, Gamma=Gam_g + Gam_v + Gam_r, Gamma_gain=Gam_g, Gamma_speed=Gam_v, Gamma_rotor=Gam_r,
                   Omega=Om,
                   dGamma_dvs=float(-2.0 * dc * (self.wq @ np.sum(hg, axis=1) + self.wg @ hv + hr_sum)))
        if want_grad:
            gx_Q = self._scatter_pos(-(self.wq / self.T)[:, None] * ev.dwsr)
            gpos = np.einsum('kj,kjd->kd', -2.0 * self.wq[:, None] * hg / self.th, ev.dgains)
            gx_G = self._scatter_pos(gpos)
            with np.errstate(invalid='ignore', divide='ignore'):
                fac = np.where(hv > 0, 2.0 * self.wg * hv / (self.vmax * np.maximum(s, 1e-300)), 0.0)
            gx_G[:, 2:4] += fac[:, None] * v
            # rotor part: explicit dependence on the state (roll, pitch) and on the slot's control
            gu_G = np.zeros((self.P, self.model.nu))
            if self.rotor:
                dG_ds = 2.0 * self.wq[:, None] * hr_diff / self.s_h                 # (pts, 4)
                dsum = np.sum(dG_ds, axis=1)
                if self.mean_hi is not None:
                    # the mean xi_i^2 depends on (roll, pitch) alone (the mixing rows of u sum to 0),
                    # with d mean / d (roll, pitch) = rotor_dx, the same as each rotor's
                    dsum = dsum + 2.0 * self.wq * h_t / self.s_h
                np.add.at(gx_G[:, 4], self.idx, dsum * ev.rotor_dx[:, 0])
                np.add.at(gx_G[:, 5], self.idx, dsum * ev.rotor_dx[:, 1])
                np.add.at(gu_G, self.slot_of_point, dG_ds @ self.rotor_du)
            gx_O = np.zeros_like(gx_G)
            gx_O[-1, :2] = 2.0 * e / L2
            out.update(gx_Q=gx_Q, gx_Gamma=gx_G, gu_Gamma=gu_G, gx_Omega=gx_O)
        return out

    def penalized(self, controls: np.ndarray, varsigma: float, mu: float,
                  pen: Optional[PenaltyOptions] = None) -> tuple[float, np.ndarray, float, dict]:
        """Q_mu of (43) and its exact gradient: (value, dQ_mu/dvartheta (P, nu), dQ_mu/dvarsigma, terms)."""
        pen = pen or self.penalty
        ev = self.evaluate(controls)
        t = self.terms(ev, varsigma, pen)
        w = varsigma ** (-pen.kappa)
        val = t['Q'] + w * (t['Gamma'] + t['Omega']) + mu * varsigma ** pen.theta
        gx = t['gx_Q'] + w * (t['gx_Gamma'] + t['gx_Omega'])
        gu = adjoint_gradient(ev.ro.A_k, ev.ro.B_k, ev.ro.slot_of_step, gx, self.P) + w * t['gu_Gamma']
        gvs = (-pen.kappa * varsigma ** (-pen.kappa - 1.0) * (t['Gamma'] + t['Omega'])
               + w * t['dGamma_dvs'] + mu * pen.theta * varsigma ** (pen.theta - 1.0))
        return float(val), gu, float(gvs), t

    def penalized_value(self, controls: np.ndarray, varsigma: float, mu: float,
                        pen: Optional[PenaltyOptions] = None) -> float:
        """Q_mu of (43) alone (:meth:`evaluate_values`): the same number as :meth:`penalized`'s value."""
        pen = pen or self.penalty
        t = self.terms(self.evaluate_values(controls), varsigma, pen, want_grad=False)
        w = varsigma ** (-pen.kappa)
        return float(t['Q'] + w * (t['Gamma'] + t['Omega']) + mu * varsigma ** pen.theta)

    def objective(self, controls: np.ndarray) -> tuple[float, np.ndarray]:
        """Q (negative R_ave) and its exact gradient (P, nu) (used by the polishing step)."""
        ev = self.evaluate(controls)
        gx = self._scatter_pos(-(self.wq / self.T)[:, None] * ev.dwsr)
        return -ev.avg_rate, adjoint_gradient(ev.ro.A_k, ev.ro.B_k, ev.ro.slot_of_step, gx, self.P)

    # ------------------------------------------------------------------ constraint checks
    def envelope_excess(self, controls: np.ndarray) -> float:
        """Largest excess of xi_i^2 (each rotor) and of their mean (the tilt limit) over the planning
        envelope's bounds (not shrunk by rotor_margin) on the slot grids, in hover units xi_h^2;
        0 inside it, for a 3-DoF model (its planning box is a bound of the NLP) or where the envelope
        is the physical one (the acceptance test's to check)."""
        if not self.rotor or self.envelope is None:
            return 0.0
        rsq = self.evaluate_values(controls).rotor_sq
        ex = -np.inf
        if self.envelope.rotor_hi < self.model.params.max_rotor_speed_squared:
            ex = float(np.max(rsq) - self.envelope.rotor_hi)
        if self.mean_hi is not None:
            ex = max(ex, float(np.max(np.mean(rsq, axis=1)) - self.envelope.mean_rotor_hi))
        return max(0.0, ex / self.s_h)

    def violation_summary(self, ev: Evaluation) -> dict:
        """Worst relative gain shortfall, speed excess, rotor-envelope excess (hover units, against
        the untightened bounds), terminal error over the whole grid."""
        ratio = np.where(self.tmask[None, :], ev.gains / self.th, np.inf)
        k, j = np.unravel_index(int(np.argmin(ratio)), ratio.shape)
        s = np.sqrt(np.sum(ev.x[:, 2:4] ** 2, axis=1))
        term = float(np.linalg.norm(ev.x[-1, :2] - self.goal))
        min_ratio = float(ratio[k, j]) if np.isfinite(ratio[k, j]) else np.inf
        t_slot = (self.idx[k] * self.dt)
        rotor = 0.0
        if self.rotor:
            vp = self.model.params
            rotor = max(0.0, float(np.max(ev.rotor_sq) - vp.max_rotor_speed_squared) / self.s_h,
                        float(vp.min_rotor_speed_squared - np.min(ev.rotor_sq)) / self.s_h)
        return dict(min_gain_ratio=min_ratio, worst_gain_t=float(t_slot), max_speed=float(s.max()),
                    terminal_error=term, rotor_excess=rotor,
                    max_violation=max(0.0, 1.0 - min_ratio, (s.max() - self.vmax) / self.vmax, term, rotor))
