"""The acceptance test of a dynamic plan (P1 / P2): may it be published as flyable?

The planner optimises on the RK4 grid of ``VehicleParams.integration_step_s`` (K steps per slot).
The acceptance test does not trust that grid: it re-integrates the plan's controls (39) from x_0
(38d) with a ``refine``-times finer step (``PlannerOptions.acceptance_refine``, default 10: 1 ms for
the 10 ms planning step) and checks, at every point of that finer grid,

- ``discretisation``: the fine positions at the planning grid's times are within
  ``max_deviation_m`` (0.05 m) of the published trajectory (the plan is not a discretisation artefact);
- ``terminal`` (38e): |p(T) - p_F| <= ``terminal_tol_m``;
- ``speed`` (38b): |v| <= V_max (1 + ``speed_rel_tol``);
- ``sensing`` (38c): Theta_r,j >= Theta_j^th (1 - ``gain_rel_tol``) for every target with slot n's
  planned beams held over the whole slot (both ends);
- ``rotor`` (6-DoF, our addition): xi_min^2 <= xi_i^2 <= xi_max^2 for each rotor with the slot's
  control, xi_max^2 = ``max_thrust_to_weight`` m g / (4 K_p);
- ``tilt``: the tilt angle acos(cos(roll) cos(pitch)) (6-DoF) or the attack angle chi (3-DoF) below
  ``max_tilt_deg`` (implied by the rotor envelope; a guard against flips);
- ``controls``: the box (41) (P2: |u_i| <= U_i^max; P1: 0 <= chi <= chi_max, |delta| <= the box);
- ``diverged``: every state finite.

Each failed check is a :class:`Violation` naming the constraint, where (slot, time, target or rotor)
and by how much; ``max_violation`` is one scalar (largest relative excess) used to compare two
infeasible iterates.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Optional, Sequence

import numpy as np

from isac_common.units import ratio_db
from uav_dynamics_sim import vehicle_models
from uav_dynamics_sim.integrate import rollout

from .options import PlannerOptions


@dataclass(frozen=True)
class Violation:
    """One failed acceptance check: its worst instance and where it happens."""

    constraint: str        # discretisation, terminal, speed, sensing, rotor, tilt, controls, diverged
    amount: float          # excess beyond the bound, in ``unit``
    unit: str
    relative: float        # excess relative to the bound's scale (feeds ``max_violation``)
    time_s: float = math.nan
    slot: int = -1
    index: int = -1        # target j (sensing), rotor i (rotor), control component (controls)
    slots: tuple = ()      # every slot where the check fails
    note: str = ''

    def text(self) -> str:
        where = []
        if self.slot >= 0:
            where.append(f'slot {self.slot}')
        if math.isfinite(self.time_s):
            where.append(f't = {self.time_s:.3f} s')
        if self.index >= 0:
            where.append({'sensing': 'target', 'rotor': 'rotor', 'controls': 'u'}.get(self.constraint, 'index')
                         + f' {self.index + (1 if self.constraint == "rotor" else 0)}')
        s = f'{self.constraint}: {self.amount:.4g} {self.unit}'
        if where:
            s += ' at ' + ', '.join(where)
        if len(self.slots) > 1:
            s += f' (fails in slots {_ranges(self.slots)})'
        if self.note:
            s += f'; {self.note}'
        return s


def _ranges(idx: Sequence[int]) -> str:
    """'0, 46-53' from [0, 46, 47, ..., 53]."""
    out, start, prev = [], None, None
    for i in list(idx) + [None]:
        if start is None:
            start = prev = i
        elif i is not None and i == prev + 1:
            prev = i
        else:
            out.append(f'{start}' if start == prev else f'{start}-{prev}')
            start = prev = i
    return ', '.join(out)


@dataclass
class Acceptance:
    """Outcome of :func:`accept` (figures over the fine grid)."""

    ok: bool
    violations: list
    refine: int
    step_s: float                      # the fine step
    terminal_error: float
    max_speed: float
    min_gain_ratio: float              # min over fine points and targets of Theta_r / Theta^th
    worst_gain_t: float
    max_deviation_m: float             # fine vs published positions at the planning grid times
    max_tilt_deg: float
    max_rotor_sq_hover: float          # max_i xi_i^2 / xi_h^2 (6-DoF; nan for 3-DoF)
    min_rotor_sq_hover: float
    controls_ok: bool
    control_bound_ratio: float
    max_violation: float
    fine_states: Optional[np.ndarray] = field(default=None, repr=False)

    @property
    def message(self) -> str:
        return '; '.join(v.text() for v in self.violations) or 'feasible'


def _fine_gains(prob: Any, xf: np.ndarray, Kf: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gains (P*(Kf+1), J) on the fine slot grids with each slot's beams held, and (slot, time) per point."""
    P = prob.P
    idx = (np.arange(P)[:, None] * Kf + np.arange(Kf + 1)[None, :]).ravel()
    slot = np.repeat(np.arange(P), Kf + 1)
    gains, _ = prob.channel.beam_pattern_gains_and_gradients(np.ascontiguousarray(xf[idx, :2]), slot)
    return gains, slot, idx


def _unreachable_note(slot_info: Sequence[Any], bad_slots: Sequence[int], Ts: float, beam_position: str) -> str:
    """Where the beamformer proved (38c) unreachable: per failing slot whose result is 'infeasible'
    (its max-min gain ratio over the slot's design points is below 1 with all of P_max on sensing),
    the binding target, the time of the binding design point and the best ratio in dB."""
    unreachable = [s for s in bad_slots if getattr(slot_info[s], 'status', 'optimal') == 'infeasible']
    if not unreachable:
        return ''
    parts, at_start = [], ''
    for s in unreachable[:6]:
        r = slot_info[s]
        n_pts = int(getattr(r, 'num_points', 1))
        k = max(int(getattr(r, 'binding_point', 0)), 0)
        if n_pts > 1:            # a slot path: its grid spans the slot uniformly
            t = (s + k / (n_pts - 1)) * Ts
        else:                    # one design point per slot
            t = (s + {'start': 0.0, 'mid': 0.5, 'end': 1.0}.get(beam_position, 0.0)) * Ts
        if s == 0 and k == 0 and (n_pts > 1 or beam_position == 'start'):
            at_start = 'proof' if n_pts == 1 else (at_start or 'path')
        parts.append(f'slot {s} target {int(getattr(r, "binding_target", -1))} at t = {t:.3f} s '
                     f'({ratio_db(float(r.min_gain_ratio), 1.0):.3g} dB)')
    note = ('threshold unreachable with P_max (beamformer max-min gain at the design points): '
            + ', '.join(parts))
    if len(unreachable) > 6:
        note += f' and {len(unreachable) - 6} more slots'
    if at_start == 'proof':      # beams designed at p_I alone: no beam meets (12) at t = 0
        note += '; slot 0 is designed at the fixed start p_I (38d): no trajectory can meet it at t = 0'
    elif at_start:               # binding at p_I, jointly with the rest of slot 0's path
        note += '; slot 0 binds at the fixed start p_I (38d)'
    return note


def accept(prob: Any, u: np.ndarray, opts: PlannerOptions, u_lo: np.ndarray, u_hi: np.ndarray,
           slot_info: Optional[Sequence[Any]] = None) -> Acceptance:
    """The acceptance test of controls ``u`` (P, nu) for ``prob`` (a :class:`TrajectoryProblem`).

    ``slot_info``: the per-slot beamformer results (``.status``, ``.min_gain_ratio``) to say when a
    sensing violation is unreachable at the slot's design position (e.g. slot 0 at the fixed p_I).
    """
    model, scn = prob.model, prob.scn
    P, K, r = prob.P, prob.K, int(opts.acceptance_refine)
    Kf = K * r
    u = np.asarray(u, dtype=float).reshape(P, model.nu)
    viol: list[Violation] = []
    coarse = prob.evaluate(u, sensitivities=False).x
    finite_c = bool(np.all(np.isfinite(coarse)))
    xf = rollout(model, prob.x0, u, prob.Ts, Kf).x if finite_c else None
    dt_f = prob.Ts / Kf
    tol_b = 1e-9
    ctrl_ok = bool(np.all(u >= u_lo - tol_b * np.abs(u_lo)) and np.all(u <= u_hi + tol_b * np.abs(u_hi)))
    with np.errstate(invalid='ignore', divide='ignore'):
        bound_ratio = float(np.max(np.where(u >= 0, u / np.where(u_hi != 0, u_hi, np.inf),
                                            u / np.where(u_lo != 0, u_lo, -np.inf))))
    if not ctrl_ok:
        ex = np.maximum(u - u_hi, u_lo - u)
        n, c = np.unravel_index(int(np.argmax(ex)), ex.shape)
        scale = max(abs(u_hi[c]), abs(u_lo[c]), 1e-12)
        viol.append(Violation('controls', float(ex[n, c]), 'above the box (41)', float(ex[n, c] / scale),
                              time_s=float(n * prob.Ts), slot=int(n), index=int(c),
                              slots=tuple(int(i) for i in np.nonzero(ex.max(axis=1) > 0)[0])))
    nan = math.nan
    if xf is None or not np.all(np.isfinite(xf)):
        viol.insert(0, Violation('diverged', math.inf, '(non-finite states)', math.inf))
        return Acceptance(ok=False, violations=viol, refine=r, step_s=dt_f, terminal_error=math.inf,
                          max_speed=math.inf, min_gain_ratio=-math.inf, worst_gain_t=nan,
                          max_deviation_m=math.inf, max_tilt_deg=math.inf, max_rotor_sq_hover=nan,
                          min_rotor_sq_hover=nan, controls_ok=ctrl_ok, control_bound_ratio=bound_ratio,
                          max_violation=math.inf)
    # discretisation
    dev = np.linalg.norm(xf[::r, :2] - coarse[:, :2], axis=1)
    kdev = int(np.argmax(dev))
    if dev[kdev] > opts.max_deviation_m:
        viol.append(Violation('discretisation', float(dev[kdev]), f'm off the published path (> {opts.max_deviation_m} m '
                              f'with a {r}x finer step)', float((dev[kdev] - opts.max_deviation_m) / opts.max_deviation_m),
                              time_s=float(kdev * prob.dt), slot=int(min(kdev // K, P - 1))))
    # terminal (38e)
    term = float(np.linalg.norm(xf[-1, :2] - prob.goal))
    if term > opts.terminal_tol_m:
        viol.append(Violation('terminal', term, f'm from p_F (> {opts.terminal_tol_m} m)',
                              (term - opts.terminal_tol_m) / opts.terminal_tol_m, time_s=float(scn.horizon_s)))
    # speed (38b)
    sp = np.linalg.norm(xf[:, 2:4], axis=1)
    ks = int(np.argmax(sp))
    vlim = prob.vmax * (1.0 + opts.speed_rel_tol)
    if sp[ks] > vlim:
        over = np.nonzero(sp > vlim)[0]
        viol.append(Violation('speed', float(sp[ks] - prob.vmax), f'm/s above V_max {prob.vmax:g} m/s',
                              float((sp[ks] - prob.vmax) / prob.vmax), time_s=float(ks * dt_f),
                              slot=int(min(ks // Kf, P - 1)), slots=tuple(sorted({int(min(k // Kf, P - 1)) for k in over}))))
    # sensing (38c)
    min_ratio, worst_t = math.inf, nan
    if np.any(prob.tmask):
        gains, slot, idx = _fine_gains(prob, xf, Kf)
        ratio = np.where(prob.tmask[None, :], gains / prob.th[None, :], np.inf)
        k, j = np.unravel_index(int(np.argmin(ratio)), ratio.shape)
        min_ratio = float(ratio[k, j])
        worst_t = float(idx[k] * dt_f)
        if min_ratio < 1.0 - opts.gain_rel_tol:
            bad = np.nonzero(ratio.min(axis=1) < 1.0 - opts.gain_rel_tol)[0]
            bad_slots = tuple(sorted({int(slot[i]) for i in bad}))
            n = int(slot[k])
            note = ''
            if slot_info is not None:
                note = _unreachable_note(slot_info, bad_slots, prob.Ts, opts.beam_position)
            viol.append(Violation('sensing', float(-ratio_db(min_ratio, 1.0)), 'dB below Theta_th',
                                  float(1.0 - min_ratio), time_s=worst_t, slot=n, index=int(j), slots=bad_slots,
                                  note=note))
    # rotor envelope and tilt
    rmax = rmin = nan
    spec = vehicle_models.spec_of(model)
    if spec.plant_state:
        vp = model.params
        idx_f = (np.arange(P)[:, None] * Kf + np.arange(Kf + 1)[None, :]).ravel()
        slot_f = np.repeat(np.arange(P), Kf + 1)
        s = model.rotor_speeds_squared(xf[idx_f], u[slot_f])
        sh = vp.hover_rotor_speed_squared
        rmax, rmin = float(s.max() / sh), float(s.min() / sh)
        ex = np.maximum(s - vp.max_rotor_speed_squared, vp.min_rotor_speed_squared - s) / sh
        if ex.max() > 1e-9:
            k, i = np.unravel_index(int(np.argmax(ex)), ex.shape)
            above = s[k, i] > vp.max_rotor_speed_squared
            bad_slots = tuple(sorted({int(slot_f[q]) for q in np.nonzero(ex.max(axis=1) > 1e-9)[0]}))
            viol.append(Violation('rotor', float(ex[k, i]),
                                  f'hover xi_h^2 {"above xi_max^2" if above else "below xi_min^2"} '
                                  f'(xi_i^2 = {s[k, i] / sh:.4g} xi_h^2)', float(ex[k, i]),
                                  time_s=float(idx_f[k] * dt_f), slot=int(slot_f[k]), index=int(i), slots=bad_slots))
        tilt = np.degrees(np.arccos(np.clip(np.cos(xf[:, 4]) * np.cos(xf[:, 5]), -1.0, 1.0)))
        kt = int(np.argmax(tilt))
    elif spec.tilt_control is not None:
        tilt = np.degrees(np.repeat(u[:, spec.tilt_control], 2))
        kt = int(np.argmax(tilt))
    else:                   # no tilt in the model (nothing to check)
        tilt, kt = np.zeros(1), 0
    max_tilt = float(tilt[kt])
    if max_tilt >= opts.max_tilt_deg:
        t_k = kt * dt_f if spec.plant_state else (kt // 2) * prob.Ts
        viol.append(Violation('tilt', max_tilt - opts.max_tilt_deg, f'deg above {opts.max_tilt_deg:g} deg',
                              (max_tilt - opts.max_tilt_deg) / opts.max_tilt_deg, time_s=float(t_k)))
    mv = max([0.0] + [v.relative for v in viol])
    return Acceptance(ok=not viol, violations=viol, refine=r, step_s=dt_f, terminal_error=term,
                      max_speed=float(sp[ks]), min_gain_ratio=min_ratio, worst_gain_t=worst_t,
                      max_deviation_m=float(dev[kdev]), max_tilt_deg=max_tilt, max_rotor_sq_hover=rmax,
                      min_rotor_sq_hover=rmin, controls_ok=ctrl_ok, control_bound_ratio=bound_ratio,
                      max_violation=mv, fine_states=xf)
