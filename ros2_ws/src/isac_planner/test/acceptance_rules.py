"""One negative case per rule of the acceptance test (isac_planner.acceptance): a real quick plan
(quick_plans.planned) handed to :func:`isac_planner.acceptance.accept` with exactly one thing
changed so that it breaks exactly that rule, and nothing else. Shared by test_plan.py (P1) and
test_plan_p2.py (P2), whose processes hold the plans already (no plan of its own here).

The figure each rule reports is checked against the plan re-integrated independently
(flyable._fine_states: scipy's DOP853 at 1 ms, not the planner's RK4), so a check that measured
the wrong quantity, or at the wrong place, fails too.

Changes, one per rule:

- ``terminal``: p_F moved 1 m (the plan still ends at the old p_F);
- ``speed``: V_max set 5 % below the plan's fastest fine point;
- ``sensing``: every Theta_j^th raised so that the worst fine point is 1 % short of it;
- ``rotor`` (6-DoF): the vehicle's thrust-to-weight lowered so that xi_max^2 is 5 % below the
  plan's largest xi_i^2;
- ``tilt``: the tilt limit set 5 deg below the plan's largest tilt (6-DoF) / attack angle (3-DoF);
- ``discretisation``: the same controls published on a grid of one RK4 step per slot;
- ``controls``: the box (41) of the first control lowered to 90 % of its largest value;
- ``diverged``: an initial speed of 1e200 m/s (finite; the states overflow within the first step).
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from isac_planner.acceptance import Acceptance, accept
from isac_planner.planner import DynamicScheme
from isac_planner.trajectory import TrajectoryProblem
from uav_dynamics_sim.models import SixDofModel

from flyable import _fine_states, _rotor_sq, fine_gain_ratios
from quick_plans import OPTS, planned, quick_scenario

RULES = {'P1': ('terminal', 'speed', 'sensing', 'tilt', 'discretisation', 'controls', 'diverged'),
         'P2': ('terminal', 'speed', 'sensing', 'rotor', 'tilt', 'discretisation', 'controls', 'diverged')}


def _rk4_one_step_per_slot(model: Any, x0: np.ndarray, controls: np.ndarray, Ts: float) -> np.ndarray:
    """Positions at the slot boundaries of classical RK4 with one step per slot (written here)."""
    x, out = np.asarray(x0, float), [np.asarray(x0, float)[:2]]
    for u in controls:
        k1 = model.f(x, u)
        k2 = model.f(x + 0.5 * Ts * k1, u)
        k3 = model.f(x + 0.5 * Ts * k2, u)
        k4 = model.f(x + Ts * k3, u)
        x = x + Ts / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x[:2])
    return np.array(out)


def refuse(scheme: str, rule: str) -> None:
    """The quick ``scheme`` plan with the one change for ``rule``: refused for that rule alone,
    with the figure the independent re-integration gives."""
    res, _ = planned(scheme)
    assert res.success, res.message
    scn = quick_scenario()
    sch = DynamicScheme(scn, scheme, OPTS)
    model, x0, K, opts = sch.model, sch.x0.copy(), sch.K, OPTS
    u, u_lo, u_hi = np.asarray(res.controls, float), sch.scaler.u_lo, sch.scaler.u_hi.copy()
    vp = scn.vehicle_params()
    xf, slot, _ = _fine_states(scn, res, model)      # DOP853, 1 ms, both ends of every slot
    Ts = scn.slot_duration_s

    def check(scn_=scn, model_=model, x0_=x0, K_=K, opts_=opts, u_hi_=u_hi) -> Acceptance:
        prob = TrajectoryProblem(scn_, model_, x0_, res.beams, K_, opts_.penalty,
                                 rotor_margin=opts_.rotor_margin, gain_margin=opts_.gain_margin)
        return accept(prob, u, opts_, u_lo, u_hi_, res.beams)

    base = check()
    assert base.ok and not base.violations, base.message          # the unchanged plan passes
    expect: float = np.nan
    index = -1
    if rule == 'terminal':
        goal = np.asarray(scn.goal, float) + np.array([1.0, 0.0])
        expect = float(np.linalg.norm(xf[-1, :2] - goal))
        chk = check(scn_=scn.replace(goal=goal))
    elif rule == 'speed':
        top = float(np.linalg.norm(xf[:, 2:4], axis=1).max())
        chk = check(scn_=scn.replace(v_max=0.95 * top))
        expect = 0.05 * top
    elif rule == 'sensing':
        ratios = fine_gain_ratios(scn, res, xf, slot)
        worst = float(ratios.min())
        index = int(np.unravel_index(int(np.argmin(ratios)), ratios.shape)[1])
        chk = check(scn_=scn.with_threshold(scn.gain_thresholds_w * worst * 1.01))
        expect = 10 * np.log10(1.01)                                    # dB below Theta_th
    elif rule == 'rotor':
        s = _rotor_sq(vp, xf, u[slot])
        hover = vp.mass * vp.g / (4 * vp.k_p)
        limit = 0.95 * float(s.max())
        vp2 = dataclasses.replace(vp, max_thrust_to_weight=4 * limit / (vp.mass * vp.g / vp.k_p))
        assert vp2.max_rotor_speed_squared == pytest.approx(limit, rel=1e-12)
        chk = check(model_=SixDofModel(vp2))
        expect = (float(s.max()) - limit) / hover                       # in hover units xi_h^2
        index = int(np.unravel_index(int(np.argmax(s)), s.shape)[1])
    elif rule == 'tilt':
        if scheme == 'P2':
            top = float(np.degrees(np.arccos(np.cos(xf[:, 4]) * np.cos(xf[:, 5]))).max())
        else:                                                           # the attack angle chi
            top = float(np.degrees(u[:, 0].max()))
        chk = check(opts_=opts.replace(max_tilt_deg=top - 5.0))
        expect = 5.0
    elif rule == 'discretisation':
        coarse = _rk4_one_step_per_slot(model, x0, u, Ts)
        ends = np.vstack([xf[0, :2]] + [xf[slot == n][-1, :2] for n in range(scn.num_slots)])
        expect = float(np.linalg.norm(coarse - ends, axis=1).max())
        chk = check(K_=1)
    elif rule == 'controls':
        u_hi[0] = 0.9 * float(u[:, 0].max())
        chk = check(u_hi_=u_hi)
        expect, index = 0.1 * float(u[:, 0].max()), 0
    elif rule == 'diverged':
        x0[2] = 1e200                      # finite, but (20)-(34) overflow within a step
        chk = check(x0_=x0)
        expect = np.inf
    else:
        raise AssertionError(f'no case for rule {rule!r}')
    assert not chk.ok
    assert [v.constraint for v in chk.violations] == [rule], chk.message
    assert chk.message.startswith(f'{rule}: '), chk.message
    v = chk.violations[0]
    if rule == 'diverged':
        assert v.amount == np.inf
    elif rule == 'discretisation':
        # the product's fine grid is RK4 at Ts / 10, the reference DOP853: a few per cent apart
        assert v.amount == pytest.approx(expect, rel=0.05), (v.amount, expect)
    else:
        assert v.amount == pytest.approx(expect, rel=1e-3, abs=1e-6), (v.amount, expect)
    if index >= 0:
        assert v.index == index, (v.index, index)
    if rule in ('rotor', 'speed', 'sensing', 'controls'):
        assert 0 <= v.slot < scn.num_slots
