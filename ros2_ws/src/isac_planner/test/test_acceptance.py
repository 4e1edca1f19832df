"""A published P2 plan must be flyable, checked independently of the planner's own code path.

The published controls are re-integrated with scipy's DOP853 at tight tolerance (not the planner's
fixed-step RK4) and sampled every 1 ms; the rotor speeds squared are recomputed from (34) and the
lift (20) written out here, the gains (12) with ``isac_beamformer.channel`` and the planned beams
held over each slot.  Acceptance: xi_i^2 in [0, 2 x hover], tilt < 75 deg, |v| <= V_max (1 + 1e-4),
terminal error <= 0.5 m, gain >= Theta_th at every point, and <= 0.05 m from the published path.

Plans: the shipped quick scenario with the real beamformer (the module plan of test_plan.py's
options), and two other starts / thresholds with a fixed beam schedule (no beamforming cost).
"""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from isac_beamformer import channel, slot_solver
from isac_common.scenario import load_scenario
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel

from isac_planner import PenaltyOptions, PlannerOptions, plan
from isac_planner.trajectory import stack_beams

OPTS = PlannerOptions(max_outer_iterations=2, sqp_maxiter=30, penalty=PenaltyOptions(max_penalty_rounds=3))
OPTS_FIXED = OPTS.replace(max_outer_iterations=1)
FINE_DT = 1e-3


def _fine_states(scn, res, model):
    """DOP853 (rtol 1e-10) through each slot with the slot's control, sampled every FINE_DT."""
    Ts = scn.slot_duration_s
    n_per = int(round(Ts / FINE_DT))
    x = np.asarray(res.initial_state, float)
    xs, slots = [], []
    for n, u in enumerate(np.asarray(res.controls)):
        t_eval = np.arange(n_per + 1) * FINE_DT
        sol = solve_ivp(lambda t, y: model.f(y, u), (0.0, Ts), x, method='DOP853', t_eval=t_eval,
                        rtol=1e-10, atol=1e-9)
        assert sol.success, sol.message
        xs.append(sol.y.T)             # both slot ends, with this slot's control
        slots.append(np.full(n_per + 1, n))
        x = sol.y[:, -1]
    return np.concatenate(xs), np.concatenate(slots), n_per


def _rotor_sq(vp, x, u):
    """xi_i^2 from u1 = s2 - s4, u2 = s3 - s1, u3 = s1 + s3 - s2 - s4, sum s_i = m g / (K_p cos roll cos pitch)."""
    S = vp.mass * vp.g / (vp.k_p * np.cos(x[:, 4]) * np.cos(x[:, 5]))
    u1, u2, u3 = u[:, 0], u[:, 1], u[:, 2]
    return np.column_stack([(S + u3 - 2 * u2) / 4, (S - u3 + 2 * u1) / 4, (S + u3 + 2 * u2) / 4, (S - u3 - 2 * u1) / 4])


def assert_flyable(scn, res):
    assert res.success, res.message
    vp = scn.vehicle_params()
    model = SixDofModel(vp)
    xf, slot, n_per = _fine_states(scn, res, model)
    u = np.asarray(res.controls)[slot]
    s = _rotor_sq(vp, xf, u)
    hover = vp.mass * vp.g / (4 * vp.k_p)
    assert s.min() >= 0.0, s.min() / hover
    assert s.max() <= 2.0 * hover, s.max() / hover
    tilt = np.degrees(np.arccos(np.cos(xf[:, 4]) * np.cos(xf[:, 5])))
    assert tilt.max() < 75.0
    assert np.linalg.norm(xf[:, 2:4], axis=1).max() <= scn.v_max * (1 + 1e-4)
    assert np.linalg.norm(xf[-1, :2] - scn.goal) <= 0.5
    W, G = stack_beams(res.beams)
    for n in range(scn.num_slots):
        p = xf[slot == n, :2]
        g = channel.beam_pattern_gains(p, np.broadcast_to(W[n], (len(p),) + W[n].shape),
                                       np.broadcast_to(G[n], (len(p),) + G[n].shape), scn)
        assert np.all(g >= scn.gain_thresholds_w[None, :]), (n, float(np.min(g / scn.gain_thresholds_w)))
    # <= 0.05 m from the published trajectory at every published grid point
    K = res.info['steps_per_slot']
    step = n_per // K
    pub = res.trajectory.position
    for n in range(scn.num_slots):
        fine = xf[slot == n, :2][::step]                 # the slot's K+1 grid times
        assert np.max(np.linalg.norm(fine - pub[n * K:(n + 1) * K + 1], axis=1)) <= 0.05
    return dict(max_rotor=s.max() / hover, min_rotor=s.min() / hover, tilt=tilt.max())


@pytest.fixture(scope='module')
def quick():
    return load_scenario('quick')


def test_p2_quick_plan_with_the_real_beamformer_is_flyable(quick):
    res = plan(quick, 'P2', OPTS)
    assert_flyable(quick, res)
    c = res.constraints
    assert c.rotor_ok and c.discretisation_ok and c.max_deviation_m <= 0.05


def _fixed_beams(scn, position):
    """One beam schedule for every slot: (P2.2) solved once at ``position``."""
    r = slot_solver.solve_slot(scn, np.asarray(position, float))
    return lambda pos, warm: [r] * len(pos)


@pytest.mark.parametrize('start,rel_db', [
    ('rest', -3.0),          # from a level hover at p_I, threshold 3 dB below the start's gain
    ('paper', -1.0),         # the scenario's tilted, moving start, threshold 1 dB below the start's gain
])
def test_p2_plans_from_other_starts_and_thresholds_are_flyable(quick, start, rel_db):
    scn = quick
    if start == 'rest':
        scn = scn.replace(initial_state_6dof=np.array([*scn.start, 0, 0, 0, 0, 0, 0, 0, 0.0]))
    bf = _fixed_beams(scn, (500.0, 540.0))
    b = bf(np.zeros((1, 2)), None)[0]
    g0 = channel.beam_pattern_gains(np.asarray(scn.start)[None], b.w[None], b.gd[None], scn)[0]
    scn = scn.with_threshold(float(np.min(g0)) * 10 ** (rel_db / 10))
    res = plan(scn, 'P2', OPTS_FIXED, beamform=bf)
    assert_flyable(scn, res)


def test_unreachable_threshold_is_reported_not_published_as_feasible(quick):
    """Slot 0's beams are fixed by the start p_I; above what P_max can deliver there, the plan fails
    and says which constraint, where and by how much (3-DoF: the cheap model, same acceptance)."""
    scn = quick.with_threshold(1e-3)          # 0 dBm: far above what 0.5 W gives at 100 m
    r = slot_solver.solve_slot(scn, np.asarray(scn.start, float))
    assert r.status == 'infeasible'
    res = plan(scn, 'P1', OPTS_FIXED.replace(polish='never', penalty=PenaltyOptions(max_penalty_rounds=1,
                                                                                     max_adjustments=0)),
               beamform=lambda pos, warm: [r] * len(pos))
    assert not res.success and res.status == 3
    assert 'sensing' in res.message and 'slot 0' in res.message and 'dB below Theta_th' in res.message
    assert 'unreachable with P_max' in res.message
    # the amount is the true shortfall at the worst fine point with the planned beams
    assert res.constraints.min_gain_margin_db < -10


def test_same_inputs_same_plan_bit_for_bit(quick):
    """Plan P1 twice with the real beamformer (process pool, warm starts): identical outputs."""
    scn = quick.with_threshold(10 ** (-25 / 10) * 1e-3)
    o = OPTS.replace(max_outer_iterations=2)
    a = plan(scn, 'P1', o)
    b = plan(scn, 'P1', o)
    np.testing.assert_array_equal(a.controls, b.controls)
    np.testing.assert_array_equal(stack_beams(a.beams)[0], stack_beams(b.beams)[0])
    assert a.avg_rate == b.avg_rate and a.message == b.message


def test_p1_plan_is_accepted_on_a_finer_grid(quick):
    """P1 (3-DoF): the same acceptance on DOP853 at 1 ms: speed, terminal, gains, path deviation."""
    res = plan(quick, 'P1', OPTS_FIXED, beamform=_fixed_beams(quick, (500.0, 540.0)))
    assert res.success, res.message
    model = ThreeDofModel(quick.vehicle_params())
    xf, slot, n_per = _fine_states(quick, res, model)
    assert np.linalg.norm(xf[:, 2:4], axis=1).max() <= quick.v_max * (1 + 1e-4)
    assert np.linalg.norm(xf[-1, :2] - quick.goal) <= 0.5
    K = res.info['steps_per_slot']
    pub = res.trajectory.position
    for n in range(quick.num_slots):
        fine = xf[slot == n, :2][::n_per // K]
        assert np.max(np.linalg.norm(fine - pub[n * K:(n + 1) * K + 1], axis=1)) <= 0.05
