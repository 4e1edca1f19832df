"""The rescue re-plan (isac_planner.rescue, ReplanSession.rescue) on flights of the plant itself.

The plan in force is the quick scenario's initial trajectory (isac_planner.initial) with
maximum-ratio beams and a sensing threshold 10 dB below its weakest gain (no beamformer solve; the
gains do not bind).  The flights are uav_dynamics_sim's PlantSimulator with the tracker the plant
node builds from the plan (conversions.flight_from_plan of its isac_common.plan.Plan), its disturbances and its clamp
counter; revisions go through the plant's own intake and adoption (plan_adoption).  The rescue's
remainder is re-integrated by scipy DOP853 of (13) written out (test_receding._dop853_grid).
"""
import threading
import time

import numpy as np
import pytest

from isac_beamformer import channel
from isac_common.scenario import load_scenario
from isac_planner import PlannerOptions
from isac_planner import receding as rc
from isac_planner.algorithm1 import steps_per_slot
from isac_planner.initial import initial_controls
from isac_planner.planner import make_model
from isac_planner.replan_session import ReplanSession, ReplanSettings
from isac_planner.rescue import (PlanPath, RescueSettings, RescueTrigger, control_saturated,
                                 unreachable_reason)
from uav_dynamics_sim.integrate import rollout
from uav_dynamics_sim.disturbances import Disturbances

pytest.importorskip('nav_msgs.msg')
pytest.importorskip('isac_msgs.msg')

STRONG = (40.0, -30.0)         # 50 N on a 3 kg vehicle: beyond what the tracker's tilt limit holds


def _plan(scheme):
    """(scenario, model, revision-0 record) of the cheap quick plan of ``scheme`` (module docstring)."""
    from isac_planner.trajectory import TrajectoryProblem
    base = load_scenario('quick')
    model, x0 = make_model(base, scheme)
    K = steps_per_slot(base)
    u0, _ = initial_controls(base, model, x0, K, PlannerOptions())
    x = rollout(model, x0, u0, base.slot_duration_s, K).x
    beams = channel.maximum_ratio_schedule(x[::K][:-1, :2], base)
    g = TrajectoryProblem(base, model, x0, beams, K).evaluate(u0, sensitivities=False).gains
    scn = base.with_threshold(float(g.min()) * 0.1)
    plan = rc.PlanInForce(scheme, 0, 0, x0, u0, beams)
    return scn, model, rc.revision_result(plan, model, scn)


@pytest.fixture(scope='module')
def p1():
    return _plan('P1')


@pytest.fixture(scope='module')
def p2():
    return _plan('P2')


class Flight:
    """The plant flying a plan record as the plant node does (revisions adopted at their boundary)."""

    def __init__(self, scn, rec, dist):
        from isac_planner.conversions import plan_of
        from uav_dynamics_sim.controller import TrackerGains
        from uav_dynamics_sim.conversions import flight_from_plan
        from uav_dynamics_sim.plan_adoption import Adoptions, RevisionIntake
        from uav_dynamics_sim.plant import PlantSimulator
        self.scn, self.vp = scn, scn.vehicle_params()
        fl = flight_from_plan(plan_of(rec, scn), self.vp, TrackerGains())
        self.t0, self.horizon = fl.t0, fl.horizon_s
        self.sim = PlantSimulator(fl.x0, self.vp, fl.tracker, dist, t0=fl.t0)
        self.adoptions, self.intake = Adoptions(), RevisionIntake()
        self.nominal = rollout(*self._rollout_args(scn, rec))
        self.clamped_log = [(0.0, 0.0)]             # (t, the plant's own clamped time so far)

    @staticmethod
    def _rollout_args(scn, rec):
        model, _ = make_model(scn, rec.scheme)
        return model, rec.initial_state, rec.controls, scn.slot_duration_s, steps_per_slot(scn)

    @property
    def t(self):
        return self.sim.t - self.t0

    def rotor_sq(self):
        s = self.sim
        return np.clip(s.model.rotor_speeds_squared(s.x, s.last_applied), 0.0, self.vp.max_rotor_speed_squared)

    def publish(self, rec):
        """A revision through the plant's own intake (the plan messages, paired, its reference)."""
        from isac_common.plan import plan_to_messages
        from isac_planner.conversions import plan_of
        from uav_dynamics_sim.conversions import stamp
        waypoints, profile = plan_to_messages(plan_of(rec, self.scn), self.scn.altitude, stamp(self.t))
        self.intake.ready('profile', profile, self.vp, True)
        ready = self.intake.ready('waypoints', waypoints, self.vp, True)
        assert ready is not None
        self.adoptions.add(ready)

    def step(self):
        if self.adoptions.pending:
            item, _ = self.adoptions.due(self.t, self.scn.slot_duration_s)
            if item is not None:
                self.adoptions.adopt(self.sim.tracker, item, self.scn.slot_duration_s)
        self.sim.step()
        self.clamped_log.append((self.t, self.sim.saturation_time_s))

    def odometry(self):
        from uav_dynamics_sim.conversions import odometry_msg, stamp
        return odometry_msg(self.sim.x, stamp(self.t), self.scn.altitude)

    def plan_position(self, t):
        """Revision 0's position at plan time t (its RK4 rollout, linear in between)."""
        ro = self.nominal
        return np.array([np.interp(t, ro.t, ro.x[:, 0]), np.interp(t, ro.t, ro.x[:, 1])])


def _trigger_run(scn, rec, dist, settings=RescueSettings()):
    """Fly the whole plan open loop, the trigger fed every sample (re-armed at once after a fire):
    [(plan time, reason, true tracking error, plant clamped time in the last window)]."""
    f = Flight(scn, rec, dist)
    trig = RescueTrigger(settings)
    path = PlanPath(f.nominal.t, f.nominal.x[:, :2])
    fires = []
    for _ in range(int(round(f.horizon / f.sim.period))):
        f.step()
        t = f.t
        err = float(np.hypot(*(f.sim.x[:2] - path.position(t))))
        why = trig.update(t, err, control_saturated(f.rotor_sq(), f.vp.max_rotor_speed_squared))
        if why:
            ts, cs = np.array(f.clamped_log).T
            recent = cs[-1] - np.interp(t - settings.window_s, ts, cs)
            fires.append((t, why, float(np.hypot(*(f.sim.x[:2] - f.plan_position(t)))), float(recent)))
            trig.disarm(-np.inf)
    return fires, f


@pytest.mark.parametrize('scheme', ['P1', 'P2'])
@pytest.mark.parametrize('profile', [
    Disturbances(),
    Disturbances(wind_force_n=(12.0, -9.0), gust_std_n=5.0, gust_tau_s=2.0, odom_pos_std_m=0.5,
                 odom_vel_std_mps=0.25, motor_tau_s=0.05, seed=0),          # disturbances.yaml `gale`
    Disturbances(wind_force_n=(14.0, -10.0), gust_std_n=6.0, gust_tau_s=1.0, seed=0)],   # `storm`
    ids=['calm', 'gale', 'storm'])
def test_no_trigger_in_calm_air_or_the_named_winds(scheme, profile, p1, p2):
    scn, _, rec = p1 if scheme == 'P1' else p2
    fires, f = _trigger_run(scn, rec, profile)
    assert fires == [], fires
    assert np.hypot(*(f.sim.x[:2] - scn.goal)) < 1.0       # these flights need no rescue


def test_trigger_fires_when_rotor_saturation_persists(p2):
    """50 N of wind with 6 N gusts: the P2 flight clamps a rotor for most of the flight and is
    lost (> 50 m off at the end); the saturation trigger fires, and at that moment the plant's own
    clamp counter has at least rescue_saturation_s in the last window."""
    scn, _, rec = p2
    cfg = RescueSettings(tracking_error_m=1e6)             # the saturation part alone
    fires, f = _trigger_run(scn, rec, Disturbances(wind_force_n=STRONG, gust_std_n=6.0, gust_tau_s=1.0, seed=0), cfg)
    assert f.sim.saturation_time_s > 5.0 and np.hypot(*(f.sim.x[:2] - scn.goal)) > 50.0
    assert fires, 'no trigger on a saturated flight'
    t, why, _, recent = fires[0]
    assert 'rotors saturated' in why and t < 3.0
    assert recent >= cfg.saturation_s - 2 * f.sim.period    # the plant's counter agrees (one period of lag)


def test_trigger_fires_when_the_flight_diverges(p1):
    """50 N steady wind on the P1 flight: the tracker's tilt limit holds no more, the vehicle
    falls > 3 m behind the plan (no rotor clamps); the tracking part fires at the first sample
    whose true distance to the plan is above rescue_tracking_error_m."""
    scn, _, rec = p1
    fires, f = _trigger_run(scn, rec, Disturbances(wind_force_n=STRONG))
    assert fires
    t, why, true_err, _ = fires[0]
    assert 'tracking error' in why and true_err > RescueSettings().tracking_error_m
    assert t < 2.0


def test_saturated_sample_and_the_reachability_bound():
    xi = 100.0
    assert control_saturated([10.0, 20.0, xi, 30.0], xi) and control_saturated([0.0, 20.0, 30.0, 40.0], xi)
    assert not control_saturated([10.0, 20.0, 99.0, 30.0], xi)
    assert not control_saturated([], xi) and not control_saturated([np.nan] * 4, xi)
    # 100 m at 30 m/s in 3 s with 0.5 m tolerance: 90.5 m reachable, not 100 m
    why = unreachable_reason(np.array([0.0, 0.0]), np.array([60.0, 80.0]), 3.0, 30.0, 0.5)
    assert 'goal unreachable' in why and '100.0 m away' in why and '3.00 s left' in why
    assert unreachable_reason(np.array([0.0, 0.0]), np.array([60.0, 80.0]), 3.4, 30.0, 0.5) == ''
    with pytest.raises(ValueError, match='rescue_saturation_s'):
        RescueSettings(saturation_s=1.0, window_s=0.5).check()
    with pytest.raises(ValueError, match='rescue_mode'):
        RescueSettings(mode='sometimes').check()


def test_node_parameters_are_the_rescue_defaults():
    params = RescueSettings.parameters()
    assert [n for n, _, _ in params] == ['rescue_' + f for f in RescueSettings.__dataclass_fields__]
    assert RescueSettings.from_params({n: v for n, v, _ in params}.__getitem__) == RescueSettings()


def _session_flight(p1, kick_at_s, kick_m, settings=ReplanSettings(min_window_slots=10, sqp_maxiter=15)):
    """Fly the P1 plan in calm air with the session fed every sample; at plan time ``kick_at_s``
    the vehicle is displaced by ``kick_m`` (its true state: the odometry shows it); no routine
    window (``min_window_slots`` 10: the rescue alone).  The
    session's loop runs in its own thread; the flight waits for the rescue's outcome before it
    flies on (zero latency in plan time).  Returns (flight, session, reports, published)."""
    scn, _, rec = p1
    f = Flight(scn, rec, Disturbances())
    session = ReplanSession(scn, settings, lambda: PlannerOptions())
    session.begin(rec)
    reports, published = [], []

    def publish(r):
        published.append(r)
        f.publish(r)
    stop = threading.Event()
    th = threading.Thread(target=session.loop, args=(stop, publish, reports.append, print), daemon=True)
    th.start()
    kicked = False
    try:
        for _ in range(int(round(f.horizon / f.sim.period))):
            session.observe_control(f.sim.last_applied, f.rotor_sq())
            session.observe(f.odometry(), f.t)
            deadline = time.monotonic() + 120.0
            while session.rescue_pending is not None and time.monotonic() < deadline:
                time.sleep(0.005)              # the rescue's outcome before the flight flies on
            assert session.rescue_pending is None, 'the rescue did not finish'
            if not kicked and f.t >= kick_at_s - 1e-9:
                f.sim.x[:2] += kick_m
                kicked = True
            f.step()
    finally:
        stop.set()
        session.wake()
        th.join(10.0)
    return f, session, [r for r in reports if r.kind == 'rescue'], published


def test_p2_flights_are_not_rescued_by_default(p2):
    """rescue_mode auto rescues P1 only: the same kick on the P2 flight triggers nothing, the
    plant flies revision 0 and its tracker brings the vehicle back (0.03 m from p_F measured; with
    rescue_mode on the adopted remainder clamped the rotors and ended 99 m off)."""
    scn, _, _ = p2
    f, session, reports, published = _session_flight(p2, 3.3 * scn.slot_duration_s, np.array([4.0, -3.0]))
    assert reports == [] and published == [] and f.adoptions.adopted == [(0, 0.0)]
    assert np.hypot(*(f.sim.x[:2] - scn.goal)) < 0.5


def test_rescue_from_a_displaced_state_is_a_remainder_adopted_at_the_next_boundary(p1):
    """Displaced by (4, -3) m in slot 3: the trigger fires at the next sample; the rescue plans the
    remainder (slots 4-9) from the state predicted at tau_4 from that measurement; DOP853 of (13)
    flies its controls from there to within terminal_tol_m of p_F; the plant adopts it at tau_4
    (one slot after the trigger's), and the flight ends within 1 m of p_F (0.11 m measured)."""
    from test_receding import _dop853_grid
    scn, _, rec = p1
    Ts = scn.slot_duration_s
    kick = np.array([4.0, -3.0])
    f, session, reports, published = _session_flight(p1, 3.3 * Ts, kick)
    outcomes = [(r.outcome, r.trigger_slot, r.first_slot) for r in reports]
    assert outcomes[:2] == [('triggered', 3, 4), ('adopted', 3, 4)], [r.text for r in reports]
    rev = published[0]
    assert rev.first_slot == 4 and len(rev.controls) == scn.num_slots - 4
    # it starts where the measured displacement puts the vehicle on the plan at tau_4: the plan
    # there + the kick (+ the calm-air tracking error, below 0.4 m on this plan)
    start_offset = np.asarray(rev.initial_state[:2]) - f.plan_position(4 * Ts)
    np.testing.assert_allclose(start_offset, kick, atol=0.4)
    assert 3.3 * Ts < session.rescue_events[0]['t'] < 3.3 * Ts + 0.05     # the first sample after the kick
    pos = _dop853_grid(scn, rev.initial_state, rev.controls, steps_per_slot(scn))
    assert np.hypot(*(pos[-1] - scn.goal)) <= PlannerOptions().terminal_tol_m + 1e-3
    # the plant switched to it exactly at tau_4 (a later rescue may follow: the tracker lags the
    # remainder's acceleration from 10 to 20 m/s by up to 4.5 m, above rescue_tracking_error_m)
    assert f.adoptions.adopted[1] == (rev.revision, pytest.approx(4 * Ts))
    assert (rev.first_slot - outcomes[0][1]) <= 2
    assert np.hypot(*(f.sim.x[:2] - scn.goal)) < 1.0


def test_a_rescue_too_close_to_its_boundary_is_adopted_one_slot_later(p1):
    """The displacement 0.03 s before tau_5 (inside replan_deadline_margin_s 0.05 s): a rescue for
    tau_5 would be late; it is planned for tau_6, two slots after the trigger's slot 4, and the
    plant adopts it there."""
    scn, _, rec = p1
    Ts = scn.slot_duration_s
    f, session, reports, published = _session_flight(p1, 5 * Ts - 0.03, np.array([4.0, 3.0]))
    outcomes = [(r.outcome, r.trigger_slot, r.first_slot) for r in reports]
    assert outcomes[:2] == [('triggered', 4, 5), ('adopted', 4, 6)], [r.text for r in reports]
    assert f.adoptions.adopted[1] == (published[0].revision, pytest.approx(6 * Ts))


def test_an_unreachable_goal_is_reported_infeasible_with_the_reason(p1):
    """Thrown 400 m off in slot 7 (2.x s left at V_max 30 m/s): the rescue says the goal is
    unreachable in the time left, publishes nothing, and the plan in force stays (revision 0)."""
    scn, _, rec = p1
    Ts = scn.slot_duration_s
    f, session, reports, published = _session_flight(p1, 7.5 * Ts, np.array([400.0, 0.0]))
    first = [r for r in reports if r.outcome != 'triggered'][0]
    assert first.outcome == 'infeasible' and 'goal unreachable in the time left' in first.message, first.text
    assert published == [] and f.adoptions.adopted == [(0, 0.0)]
    assert session.rescue_counts['infeasible'] >= 1 and session.rescue_counts['adopted'] == 0


def _metrics_of(reports):
    """metrics.json's ``rescue`` entry and the verdict of a missed flight from the session's rescue
    reports, as the node publishes them (PlannerStatus, conversions.replan_status_msg) and the
    analysis records them (the fields isac_analysis.analyze reads)."""
    from isac_analysis import metrics as mt, verdict as vd
    from isac_analysis.metrics.sections import _replan
    from isac_planner.conversions import replan_status_msg
    from uav_dynamics_sim.conversions import stamp
    data = mt.MissionData()
    for r in reports:
        msg = replan_status_msg('P1', r.revision, r.first_slot, r.latency_s, r.outcome, r.counts, r.message,
                                stamp(0.0), r.kind, r.trigger_slot)
        data.planner_status.append({'phase': msg.phase, 'outer_iteration': int(msg.outer_iteration),
                                    'message': msg.message, 'replan_outcome': msg.replan_outcome,
                                    'replan_first_slot': int(msg.replan_first_slot),
                                    'replan_latency_s': float(msg.replan_latency_s)})
    m = {}
    _replan(data, m)
    m.update(final_position_error_m=40.0, time_below_threshold_s=0.0, saturation_time_s=0.0, horizon_s=10.0)
    v = vd.judge(m, vd.default_bounds())
    return m, v, vd.describe(v)


def test_metrics_and_verdict_name_the_rescues(p1):
    """An adopted rescue: metrics count it with its adoption latency in slots (1) and it is no
    routine replan; an unreachable goal: metrics carry the reason and the verdict line names it."""
    scn, _, _ = p1
    _, _, reports, _ = _session_flight(p1, 3.3 * scn.slot_duration_s, np.array([4.0, -3.0]))
    m, _, _ = _metrics_of(reports)
    assert m['rescue']['triggered'] >= 1 and m['rescue']['adopted'] >= 1 and m['rescue']['adoption_slots'][0] == 1
    assert m['replan']['adopted'] == 0 and m['replan']['enabled'] is False
    _, _, reports, _ = _session_flight(p1, 7.5 * scn.slot_duration_s, np.array([400.0, 0.0]))
    m, v, line = _metrics_of(reports)
    assert m['rescue']['adopted'] == 0 and m['rescue']['infeasible'] >= 1
    assert 'goal unreachable in the time left' in m['rescue']['infeasible_reasons'][0]
    assert v['held'] is False and line.startswith('completed with violations: final position error 40 m')
    assert 'rescue re-plan infeasible: remainder slots 8-9 from the measured state: goal unreachable' in line


def test_a_routine_window_finishing_after_a_trigger_is_dropped_for_the_rescue(p1):
    """Priority: a routine window replan measured before a kick that ends once the kick's trigger
    is pending is not published (reported 'late', the rescue's to come); the same replan without a
    pending rescue (a second session fed the same samples, no kick) is adopted."""
    scn, _, rec = p1
    f = Flight(scn, rec, Disturbances())
    sessions = [ReplanSession(scn, ReplanSettings(horizon_slots=3, sqp_maxiter=5), lambda: PlannerOptions())
                for _ in range(2)]
    for ss in sessions:
        ss.begin(rec)
    while f.t < 1.2 * scn.slot_duration_s:
        odom = f.odometry()
        for ss in sessions:
            ss.observe_control(f.sim.last_applied, f.rotor_sq())
            ss.observe(odom, f.t)
        f.step()
    odom, t = f.odometry(), f.t                           # the routine replan's measurement
    for ss in sessions:
        ss.observe(odom, t)
    f.sim.x[:2] += 5.0                                    # a kick: the trigger fires at the next sample
    f.step()
    kicked, calm = sessions
    kicked.observe(f.odometry(), f.t)
    assert kicked.rescue_pending is not None and kicked.rescue_pending[0] == 1
    assert calm.rescue_pending is None
    for ss, outcome, n in ((calm, 'adopted', 1), (kicked, 'late', 0)):
        published, reports = [], []
        ss.replan_once(2, odom, t, threading.Event(), published.append, reports.append)
        assert [r.outcome for r in reports] == [outcome] and len(published) == n, [r.text for r in reports]
    assert 'rescue' in reports[0].message
