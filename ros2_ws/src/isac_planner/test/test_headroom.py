"""Authority headroom (issue 27 item 2): the planner plans inside the planning envelope
(``plan_rotor_fraction``, ``plan_max_tilt_deg``) while the acceptance test checks the physical one.

The quick scenario's cached plans (quick_plans.py, default options: headroom on).  The rotor speeds
squared and the tilt are recomputed here from the plan's states and controls with the formulas of
flyable.py (mixing (34) and the lift (20)), not with the planner's envelope code.
"""
import dataclasses
import math

import numpy as np

from flyable import _rotor_sq
from quick_plans import OPTS, planned
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel

from isac_planner.exact_penalty import ControlScaler, check_plan
from isac_planner.planner import DynamicScheme
from isac_planner.trajectory import TrajectoryProblem

# The plan may pass its planning bound by this much (in hover units xi_h^2 of xi_i^2): the exact
# penalty's relaxation varsigma^epsilon O at the end of Algorithm 2 (the planner aims rotor_margin =
# 2e-3 xi_h^2 inside).
ROTOR_TOL_HOVER = 1e-3


def _grid(res):
    """(states, the control acting) at every planning grid point, both ends of every slot."""
    K = res.info['steps_per_slot']
    x = res.trajectory.state
    P = len(res.controls)
    idx = (np.arange(P)[:, None] * K + np.arange(K + 1)[None, :]).ravel()
    return x[idx], np.asarray(res.controls)[np.repeat(np.arange(P), K + 1)]


def test_p2_plan_stays_inside_the_planning_envelope_at_every_grid_point(scn):
    res, _ = planned('P2')
    assert res.success, res.message
    vp = scn.vehicle_params()
    hover = vp.mass * vp.g / (4.0 * vp.k_p)
    xs, us = _grid(res)
    s = _rotor_sq(vp, xs, us) / hover                                    # xi_i^2 in hover units
    top = OPTS.plan_rotor_fraction * vp.max_thrust_to_weight              # planning bound, hover units
    assert s.max() <= top + ROTOR_TOL_HOVER, (s.max(), top)
    tilt = np.degrees(np.arccos(np.cos(xs[:, 4]) * np.cos(xs[:, 5])))
    # tilt limit: the mean rotor xi_h^2 / cos(tilt) within the same tolerance
    tilt_tol = math.degrees(math.acos(1.0 / (1.0 / math.cos(math.radians(OPTS.plan_max_tilt_deg)) + ROTOR_TOL_HOVER))) \
        - OPTS.plan_max_tilt_deg
    assert tilt.max() <= OPTS.plan_max_tilt_deg + tilt_tol, tilt.max()
    # the headroom binds on the quick scenario (the physical plan peaks at 2.0 x hover, 59.8 deg):
    # the plan goes up to the planning envelope, not beyond it
    assert s.max() > top - 0.05 or tilt.max() > OPTS.plan_max_tilt_deg - 1.0, (s.max(), tilt.max())


def test_p1_plan_stays_inside_the_planning_envelope(scn):
    """P1: the attack angle chi of every slot below the tilt limit, and its lift m g / cos(chi) of
    (13) below the rotor fraction of the vehicle's maximum thrust."""
    res, _ = planned('P1')
    assert res.success, res.message
    vp = scn.vehicle_params()
    chi = np.asarray(res.controls)[:, 0]
    assert np.degrees(chi.max()) <= OPTS.plan_max_tilt_deg + 1e-9
    assert 1.0 / np.cos(chi.max()) <= OPTS.plan_rotor_fraction * vp.max_thrust_to_weight + 1e-9
    assert chi.max() <= vp.chi_max + 1e-12


def test_acceptance_refuses_only_physical_violations(scn):
    """The P2 and P1 plans, checked with a planning envelope far inside what they use (rotor
    fraction 0.55, tilt 5 deg): accepted (the acceptance test checks the physical envelope).  The
    same controls on a vehicle whose physical envelope is below what they use: refused."""
    tight = OPTS.replace(plan_rotor_fraction=0.55, plan_max_tilt_deg=5.0)
    for scheme in ('P2', 'P1'):
        res, _ = planned(scheme)
        u = np.asarray(res.controls)
        sch = DynamicScheme(scn, scheme, tight)
        vp = scn.vehicle_params()
        if scheme == 'P2':
            xs, us = _grid(res)
            peak = _rotor_sq(vp, xs, us).max() / vp.hover_rotor_speed_squared
            assert peak > tight.plan_rotor_fraction * vp.max_thrust_to_weight    # beyond the tight envelope
        else:
            assert np.degrees(u[:, 0].max()) > tight.plan_max_tilt_deg
            assert np.all(sch.scaler.u_hi[0] < u[:, 0].max())               # the planning box excludes it
        chk = check_plan(sch.problem(res.beams), u, tight, sch.scaler, res.beams)
        assert chk.ok, (scheme, chk.message)
        # the physical envelope just below the plan's use: the acceptance test refuses it
        if scheme == 'P2':
            low = dataclasses.replace(vp, max_thrust_to_weight=0.99 * peak)
            model, x0 = SixDofModel(low), sch.x0
            kind = 'rotor'
        else:
            low = dataclasses.replace(vp, chi_max=0.99 * float(u[:, 0].max()))
            model, x0 = ThreeDofModel(low), sch.x0
            kind = 'controls'
        prob = TrajectoryProblem(scn, model, x0, res.beams, sch.K)
        bad = check_plan(prob, u, OPTS, ControlScaler(model, OPTS, sch.P), res.beams)
        assert not bad.ok and {v.constraint for v in bad.violations} == {kind}, (scheme, bad.message)
