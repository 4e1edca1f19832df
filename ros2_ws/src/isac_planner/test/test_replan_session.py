"""The planner node's replanning bookkeeping without a graph (isac_planner.replan_session): which
boundaries are replanned for, the deadline, odometry taken in plan-time order, the parameter
checks; the measured state read back from the plant's own odometry message; the beamformer request
and the refusal of a short answer; the final progress of a run."""
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from isac_planner.options import PlannerOptions
from isac_planner.replan_session import (ReplanSession, ReplanSettings, check_planner_config, late_reason,
                                         replan_action)


def test_replans_every_kth_boundary_until_the_window_is_too_short():
    cfg = ReplanSettings(every_slots=2, min_window_slots=3)
    actions = [replan_action(s, 10, cfg) for s in range(10)]
    # slot s replans for boundary s + 1, which leaves 10 - (s + 1) slots: at least 3 up to s = 6
    assert actions == ['replan', 'skip', 'replan', 'skip', 'replan', 'skip', 'replan', 'stop', 'stop', 'stop']


def test_a_replan_is_late_within_the_margin_of_its_boundary():
    assert late_reason(now=2.94, margin_s=0.05, first=3, slot_dur=1.0) is None
    reason = late_reason(now=2.96, margin_s=0.05, first=3, slot_dur=1.0)
    assert 'slot 3' in reason and 't = 3.000 s' in reason and 'the plan in force stays' in reason


@pytest.mark.parametrize('scheme, replan, cfg, word', [
    ('P3', 'off', ReplanSettings(), 'scheme'),
    ('P1', 'sometimes', ReplanSettings(), 'replan'),
    ('P1', 'receding', ReplanSettings(prediction='oracle'), 'replan_prediction'),
    ('P0', 'receding', ReplanSettings(), 'dynamic scheme'),
    ('P2', 'receding', ReplanSettings(horizon_slots=0), 'replan_horizon_slots'),
    ('P1', 'receding', ReplanSettings(disturbance='wind'), 'replan_disturbance'),
    ('P2', 'receding', ReplanSettings(disturbance='estimate'), 'needs P1'),
])
def test_config_errors_name_their_parameter(scheme, replan, cfg, word):
    with pytest.raises(ValueError, match=word):
        check_planner_config(scheme, replan, cfg)


def test_settings_read_from_the_node_parameter_names():
    names = {}
    cfg = ReplanSettings.from_params(lambda name: names.setdefault(name, 7))
    assert set(names) == {'replan_' + f for f in ReplanSettings.__dataclass_fields__}
    assert cfg.every_slots == 7 and cfg.deadline_margin_s == 7.0
    check_planner_config('P0', 'off', ReplanSettings())


def test_node_parameters_are_the_settings_defaults():
    params = ReplanSettings.parameters()
    assert [n for n, _, _ in params] == ['replan_' + f for f in ReplanSettings.__dataclass_fields__]
    assert all(text for _, _, text in params)
    declared = {n: v for n, v, _ in params}
    assert ReplanSettings.from_params(declared.__getitem__) == ReplanSettings()


def test_planner_options_from_the_node_parameters():
    node = {'max_outer_iterations': 3, 'rel_gain_tol': 0.01, 'abs_gain_tol': 0.0, 'sqp_maxiter': 20,
            'beam_position': 'start', 'workers': 4, 'gain_margin': 0.12, 'plan_rotor_fraction': 0.9,
            'plan_max_tilt_deg': 40.0}
    o = PlannerOptions.from_params(node.__getitem__)
    assert (o.max_outer_iterations, o.rel_gain_tol, o.abs_gain_tol, o.sqp_maxiter, o.beam_position,
            o.beamform_workers, o.gain_margin, o.plan_rotor_fraction, o.plan_max_tilt_deg) == (
        3, 0.01, None, 20, 'start', 4, 0.12, 0.9, 40.0)   # abs_gain_tol 0: off
    assert PlannerOptions.from_params({**node, 'abs_gain_tol': 0.5}.__getitem__).abs_gain_tol == 0.5
    assert o.replace(max_outer_iterations=6, rel_gain_tol=1e-3, sqp_maxiter=60, beam_position='slot',
                     beamform_workers=2, gain_margin=2e-3, plan_rotor_fraction=0.8,
                     plan_max_tilt_deg=50.0) == PlannerOptions()   # the rest: the defaults
    with pytest.raises(ValueError, match='plan_rotor_fraction'):     # bad headroom: one line
        PlannerOptions.from_params({**node, 'plan_rotor_fraction': 1.5}.__getitem__)


def test_progress_as_the_node_reports_and_logs_it():
    from isac_planner.conversions import as_published, progress_line
    p = SimpleNamespace(scheme='P1', phase='done', outer=2, inner=0, avg_rate=1.5, penalty=2.0,
                        max_constraint_violation=0.0, elapsed_s=3.21, message='converged')
    assert as_published(p).phase == 'publishing'            # 'done' only once on the latched topics
    assert progress_line(p) == ('[P1] publishing outer 2 inner 0: R_ave 1.5000 mu 2 violation 0 (3.2 s) '
                                'converged')
    p.phase, p.message = 'done', 'plan published: ok'
    assert as_published(p).phase == 'done'
    p.phase, p.inner = 'trajectory', 3
    assert progress_line(p) is None                         # the trajectory step logs its first inner only


def test_odometry_in_plan_time_order_wakes_the_loop_once_per_slot(scn):
    Ts = scn.slot_duration_s
    session = ReplanSession(scn, ReplanSettings(), PlannerOptions)
    assert session.plan_time() == -np.inf
    session.observe('before the start', -0.5)              # sim time before the plan's t = 0: ignored
    assert session.odom is None
    for t in (0.2 * Ts, 1.1 * Ts, 0.5 * Ts):               # the last one is older: ignored
        session.observe(t, t)
    assert session.plan_time() == pytest.approx(1.1 * Ts) and session.odom_slot == 1
    session.observe('end', scn.horizon_s)
    assert session.odom_slot == scn.num_slots


def test_loop_stops_when_too_little_mission_is_left(scn):
    session = ReplanSession(scn, ReplanSettings(min_window_slots=scn.num_slots), PlannerOptions)
    calls = []
    session.observe('odom', 0.0)
    t = threading.Thread(target=session.loop, args=(threading.Event(), calls.append, calls.append, calls.append))
    t.start()
    t.join(5.0)
    assert not t.is_alive() and calls == []


def test_a_failing_replan_whose_report_raises_does_not_end_the_loop(scn):
    """Replans that fail (odometry that is no Odometry message) are reported as failed; a report
    that raises itself (as rclpy's logger once did) does not end the thread: the next boundary
    is replanned and reported."""
    Ts = scn.slot_duration_s
    session = ReplanSession(scn, ReplanSettings(), PlannerOptions)
    reports, logged = [], []

    def report(r):
        reports.append(r)
        if len(reports) == 1:
            raise ValueError('Logger severity cannot be changed between calls')
    stop = threading.Event()
    session.observe('not an odometry message', 0.1 * Ts)
    t = threading.Thread(target=session.loop, args=(stop, None, report, logged.append), daemon=True)
    t.start()
    deadline = time.monotonic() + 10.0
    while not reports and time.monotonic() < deadline:
        time.sleep(0.01)
    session.observe('not an odometry message', 1.1 * Ts)   # the next slot: a second replan
    while len(reports) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    stop.set()
    session.wake()
    t.join(5.0)
    assert [r.outcome for r in reports] == ['failed', 'failed'], reports
    assert any('Logger severity' in text for text in logged) and not t.is_alive()


def _dynamic_plan(scn, scheme):
    from isac_planner.planner import make_model
    model, x0 = make_model(scn, scheme)
    return SimpleNamespace(model=model.name, scheme=scheme, initial_state=x0,
                           controls=np.zeros((scn.num_slots, model.nu)), beams=[None] * scn.num_slots)


def test_wind_estimated_from_the_plants_odometry_by_the_sessions_observer(scn):
    """The plant flies under a constant wind force, its odometry and control messages go through
    observe() / observe_control(): the session's disturbance observer estimates the configured
    force / mass (the plant's own term) after 1.3 slots; it is planned with for P1 'auto' only
    (``estimate``), used by the prediction unless 'none', and no estimate before half a slot."""
    pytest.importorskip('nav_msgs.msg')
    from uav_dynamics_sim.conversions import odometry_msg, stamp
    from uav_dynamics_sim.disturbances import Disturbances
    from uav_dynamics_sim.plant import PlantSimulator
    vp, Ts = scn.vehicle_params(), scn.slot_duration_s
    wind = np.array([14.0, -10.0])
    sim = PlantSimulator(np.array([450.0, 525.0, 5.0, -9.0, -0.1, 0.2, 0.0, 0.0, 0.0, 0.0]), vp, None,
                         Disturbances(wind_force_n=tuple(wind)))
    sessions = {}
    for scheme, d in (('P1', 'auto'), ('P2', 'auto'), ('P1', 'none')):
        sessions[scheme, d] = ReplanSession(scn, ReplanSettings(disturbance=d), PlannerOptions)
        sessions[scheme, d].begin(_dynamic_plan(scn, scheme))
    early = ReplanSession(scn, ReplanSettings(), PlannerOptions)
    n = int(round(1.3 * Ts / sim.period))
    u = (-10.0, 25.0, 0.0)
    for k in range(n + 1):
        odom = odometry_msg(sim.x, stamp(sim.t), scn.altitude)
        for ss in sessions.values():
            ss.observe(odom, sim.t)
            ss.observe_control(u)
        if sim.t < 0.3 * Ts:
            early.observe(odom, sim.t)
        sim.step(u_override=u)
    p1 = sessions['P1', 'auto']
    assert p1.estimate and not sessions['P2', 'auto'].estimate and not sessions['P1', 'none'].estimate
    np.testing.assert_allclose(p1.disturbance_estimate(1.3 * Ts), wind / vp.mass, atol=0.02)
    np.testing.assert_allclose(sessions['P2', 'auto'].disturbance_estimate(1.3 * Ts), wind / vp.mass, atol=0.02)
    est = p1.force_estimate()
    np.testing.assert_allclose(est.force_n, wind, atol=0.06)
    assert est.samples == n + 1 and est.std_n.max() < 3.0
    assert early.disturbance_estimate(0.3 * Ts) is None              # less than half a slot of odometry
    assert sessions['P1', 'none'].disturbance_estimate(1.3 * Ts) is None


def test_disturbance_estimate_message_and_the_observers_input_validators():
    """The published message carries the force, its covariance in the x, y block (z: not
    estimated, variance -1) and force / mass; odometry with a NaN twist and a control that is not
    a 6-DoF one are refused (the node drops them before the observer)."""
    pytest.importorskip('isac_msgs.msg')
    from isac_common import validation
    from isac_msgs.msg import ControlInput
    from isac_planner.conversions import disturbance_estimate_msg
    from uav_dynamics_sim.conversions import control_msg, odometry_msg, stamp
    from uav_dynamics_sim.disturbance_observer import ForceEstimate
    est = ForceEstimate(t=2.0, force_n=np.array([12.0, -9.0]), covariance_n2=np.array([[4.0, 0.5], [0.5, 9.0]]),
                        accel_mps2=np.array([4.0, -3.0]), samples=201)
    m = disturbance_estimate_msg(est, stamp(2.0))
    assert (m.force.x, m.force.y, m.force.z) == (12.0, -9.0, 0.0) and m.samples == 201
    assert list(m.force_covariance) == [4.0, 0.5, 0.0, 0.5, 9.0, 0.0, 0.0, 0.0, -1.0]
    assert (m.acceleration.x, m.acceleration.y) == (4.0, -3.0) and m.header.frame_id == 'map'
    odom = odometry_msg(np.arange(10.0), stamp(1.0), 100.0)
    assert validation.odometry_state(odom) == (0.0, 1.0)
    odom.twist.twist.linear.y = float('nan')
    with pytest.raises(validation.MessageError, match='twist'):
        validation.odometry_state(odom)
    assert validation.applied_control(control_msg(np.array([1.0, 2.0, 3.0]), np.zeros(4), False, stamp(1.0))) \
        == [1.0, 2.0, 3.0]
    with pytest.raises(validation.MessageError, match='6dof'):
        validation.applied_control(ControlInput(model='3dof', values=[0.1, 0.2]))


def test_beamformer_request_and_a_short_answer_refused(scn):
    pytest.importorskip('isac_msgs.srv')
    from isac_common.errors import InputError
    from isac_common.limits import DEFAULT_LIMITS
    from isac_msgs.srv import SolveBeamforming
    from isac_planner.conversions import slots_from_response, solve_request
    paths = np.arange(3 * 4 * 2, dtype=float).reshape(3, 4, 2)          # P = 3 slots, K = 4 points each
    req = solve_request(paths, [None, None, None], scn)
    assert req.positions_per_slot == 4 and len(req.positions) == 12 and len(req.warm_start) == 0
    assert [(p.x, p.y, p.z) for p in req.positions[4:5]] == [(8.0, 9.0, scn.altitude)]
    assert solve_request(paths[:, 0], None, scn).positions_per_slot == 1
    with pytest.raises(InputError, match='slots'):                        # 0 slots for 3: refused, not used
        slots_from_response(SolveBeamforming.Response(), 3, scn, DEFAULT_LIMITS)


def test_final_progress_is_done_only_for_an_accepted_plan():
    from isac_planner.results import INFEASIBLE_PLAN_PREFIX, failed_progress, final_progress
    c = SimpleNamespace(min_gain_margin_rel=-0.02, max_speed=31.0, v_max=30.0, terminal_error_m=0.01)
    res = SimpleNamespace(success=False, status=3, nit=4, avg_rate=5.5, message='gain', constraints=c)
    p = final_progress(res, 'P2', 1.0)
    assert p.phase == 'failed' and p.message == INFEASIBLE_PLAN_PREFIX + 'gain' and not p.converged
    assert p.max_constraint_violation == pytest.approx(1 / 30)           # overspeed 31/30 - 1 is the largest
    res.success, res.status = True, 0
    p = final_progress(res, 'P2', 1.0)
    assert p.phase == 'done' and p.message.startswith('plan published') and p.converged and p.outer == 4
    assert np.isnan(failed_progress('P1', 'no beamformer', 2.0).avg_rate)
