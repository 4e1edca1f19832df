"""Graph tests of the plant node: a short 6-DoF plan flown on sim time with feed-forward,
odometry and a `complete` status with the final error; malformed plans leave it alive."""
import math

import numpy as np
import pytest
from geometry_msgs.msg import Point, Vector3

from graph import latched_qos



def make_plan(stamp_sec=5):
    """A quick-scenario P2-like plan: hover-trim controls from the paper's initial state,
    rolled out with the shared model code (what the planner would publish)."""
    from isac_msgs.msg import ControlProfile, Waypoints
    from isac_common.scenario import load_scenario
    from uav_dynamics_sim.reference import plan_from_profile
    scn = load_scenario('quick')
    P = scn.num_slots
    slot_times = np.linspace(0.0, scn.horizon_s, P + 1)
    # doublets (+a, -a, -a, +a) that exercise the envelope from the paper's initial state: roll
    # 0.35..0.82 rad, pitch -0.46..0.16 rad, speed up to 20 m/s, rotors up to 83 % of their limit
    a1, a2 = np.array([-1000.0, 600.0, 8000.0]), np.array([700.0, -900.0, -6000.0])
    values = np.array([a1, -a1, -a1, a1, a2, -a2, -a2, a2] + [np.zeros(3)] * (P - 8))
    x0 = scn.initial_state_6dof
    _, ref = plan_from_profile(slot_times, values, x0, scn.vehicle_params())
    prof = ControlProfile(model='6dof', slot_times=slot_times.tolist(), num_controls=3,
                          values=values.ravel().tolist(), initial_state=x0.tolist(),
                          integration_step_s=0.01)
    prof.header.stamp.sec = stamp_sec
    d = ref.data
    wp = Waypoints(scheme='P2', t=ref.t.tolist(),
                   position=[Point(x=r[0], y=r[1], z=100.0) for r in d],
                   velocity=[Vector3(x=r[2], y=r[3]) for r in d],
                   acceleration=[Vector3(x=r[4], y=r[5]) for r in d],
                   attitude=[Vector3(x=r[6], y=r[7], z=r[8]) for r in d])
    wp.header.stamp.sec = stamp_sec
    return scn, prof, wp, ref


def _all_samples_qos():
    """Reliable, and deep enough to hold every odometry sample of a flight unread."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    return QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE)


def _assert_every_sample(t, horizon_s):
    """The stamps are the full 100 Hz grid 0, 0.01, ..., T: no sample lost (the topic is reliable)."""
    grid = np.arange(int(round(horizon_s * 100)) + 1) / 100.0
    assert len(t) == len(grid), f'{len(t)} odometry samples, expected {len(grid)}'
    np.testing.assert_allclose(t, grid, rtol=0, atol=1e-6)


def start_plant(graph, **params):
    base = {'scenario': 'quick', 'real_time_factor': 10.0}
    base.update(params)
    # the plant imports numba and loads its compiled kernels: slow to come up on a loaded machine
    return graph.run_node('plant', 'uav_dynamics_sim', 'plant', node_name='plant', params=base, timeout=90.0,
                          ready_nodes=['plant'], ready_topics=['/uav/odometry', '/uav/flight_status'])


def test_plant_flies_a_plan_with_feedforward(graph, test_node):
    from isac_msgs.msg import ControlProfile, FlightStatus, Waypoints
    from nav_msgs.msg import Odometry
    scn, prof, wp, ref = make_plan()
    start_plant(graph)
    odom = test_node.collect(Odometry, '/uav/odometry', qos=_all_samples_qos())
    status = test_node.collect(FlightStatus, '/uav/flight_status', qos=latched_qos())
    test_node.wait_for_publishers('/uav/odometry')   # volatile: the t = 0 sample needs a matched reader
    pub_p = test_node.publisher(ControlProfile, '/isac/plan/control_profile', latched_qos())
    pub_w = test_node.publisher(Waypoints, '/isac/plan/waypoints', latched_qos())
    pub_p.publish(prof)
    pub_w.publish(wp)
    done = test_node.next(status, 60.0, 'complete status', lambda m: m.state == 'complete')
    assert abs(done.t - scn.horizon_s) < 1e-6
    # every 100 Hz sample of the flight (reliable topic, a reader deep enough for all of them)
    samples = [m for m in _drain(odom, t_end=scn.horizon_s) if _stamp_t(m) >= 0.0]
    t = np.array([_stamp_t(m) for m in samples])
    _assert_every_sample(t, scn.horizon_s)
    # the flown path is the profile's own flight integrated independently (solve_ivp), not the
    # feed-forward's rollout: < 1 cm
    truth = _profile_solve_ivp(prof, t)
    xy = np.array([(m.pose.pose.position.x, m.pose.pose.position.y) for m in samples])
    assert np.hypot(*(xy - truth[:, :2]).T).max() < 0.01
    assert done.final_position_error_m == pytest.approx(float(np.hypot(*(truth[-1, :2] - scn.goal))), abs=0.01)
    test_node.node.destroy_publisher(pub_p)
    test_node.node.destroy_publisher(pub_w)


def test_malformed_plans_leave_the_node_alive(graph, test_node):
    from isac_msgs.msg import FlightStatus, Waypoints
    proc = start_plant(graph)
    pub_w = test_node.publisher(Waypoints, '/isac/plan/waypoints', latched_qos())
    bad = Waypoints(scheme='P0', t=[0.0, 1.0, 1.0], position=[Point(), Point(), Point()])
    pub_w.publish(bad)
    proc.wait_for_output('not strictly increasing', timeout=15.0)
    pub_w.publish(Waypoints(scheme='P0', t=[0.0], position=[Point()]))
    proc.wait_for_output('at least 2 are needed', timeout=15.0)
    pub_w.publish(Waypoints(scheme='P0', t=[0.0, 1.0], position=[Point(x=float('nan')), Point()]))
    proc.wait_for_output('NaN or inf', timeout=15.0)
    assert proc.returncode is None
    # Still serving: a valid (model-free) plan is flown to completion.
    status = test_node.collect(FlightStatus, '/uav/flight_status', qos=latched_qos())
    t = np.linspace(0.0, 2.0, 21)
    good = Waypoints(scheme='P0', t=t.tolist(),
                     position=[Point(x=450.0 + 2.0 * s, y=525.0, z=100.0) for s in t])
    pub_w.publish(good)
    done = test_node.next(status, 60.0, 'complete status', lambda m: m.state == 'complete')
    assert done.t == pytest.approx(2.0)
    test_node.node.destroy_publisher(pub_w)


# ---------------------------------------------------------------------------------------------
# Delivery order of the latched plan topics, and each scheme's start state
# ---------------------------------------------------------------------------------------------
def _stamp_t(m):
    from isac_common.simtime import plan_time
    return plan_time(m.header.stamp)


def _drain(q, t_end=None, timeout=30.0):
    """Everything in the queue; with ``t_end``, wait until a sample stamped at or after it is in
    (the status can overtake the last odometry in the subscriber's queue on a loaded machine)."""
    import queue
    import time
    out, deadline = [], time.monotonic() + timeout
    while True:
        try:
            out.append(q.get(timeout=0.2 if t_end is not None else 0.0))
        except queue.Empty:
            if t_end is None or time.monotonic() > deadline or (out and _stamp_t(out[-1]) >= t_end - 1e-6):
                return out


def _euler(q):
    """ZYX (roll, pitch, yaw) of an odometry quaternion (written here, not the plant's code)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return (math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)), math.asin(2 * (w * y - z * x)),
            math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def _odom_state(m):
    r, p, y = _euler(m.pose.pose.orientation)
    tw = m.twist.twist
    return np.array([m.pose.pose.position.x, m.pose.pose.position.y, tw.linear.x, tw.linear.y, r, p, y,
                     tw.angular.x, tw.angular.y, tw.angular.z])


def _profile_solve_ivp(prof, t_eval):
    """The profile's own flight, integrated independently of planner and plant: scipy solve_ivp
    (DOP853, tight tolerance) of (36) slot by slot with its controls held."""
    from scipy.integrate import solve_ivp
    from isac_common.vehicle import VehicleParams
    from uav_dynamics_sim.models import SixDofModel
    model = SixDofModel(VehicleParams())
    st = np.asarray(prof.slot_times)
    U = np.asarray(prof.values).reshape(-1, 3)
    x, out = np.asarray(prof.initial_state, dtype=float), []
    for n in range(len(U)):
        last = n + 1 == len(U)
        ts = t_eval[(t_eval >= st[n]) & ((t_eval <= st[n + 1]) if last else (t_eval < st[n + 1]))]
        sol = solve_ivp(lambda _t, xx: model.f(xx, U[n]), (st[n], st[n + 1]), x, method='DOP853',
                        rtol=1e-10, atol=1e-10, dense_output=True)
        if len(ts):
            out.extend(sol.sol(ts).T)
        x = sol.y[:, -1]
    return np.array(out)


@pytest.mark.parametrize('profile_first', [True, False], ids=['profile-first', 'waypoints-first'])
def test_feedforward_flight_in_either_delivery_order(graph, test_node, profile_first):
    """Latched topics have no order across topics: either one taken by the plant before the other is sent must
    still give the feed-forward flight (log line, and odometry on the profile's own trajectory)."""
    from isac_common import topics
    from isac_msgs.msg import ControlProfile, FlightStatus, Waypoints
    from nav_msgs.msg import Odometry
    scn, prof, wp, _ = make_plan(stamp_sec=7)
    proc = start_plant(graph)
    odom = test_node.collect(Odometry, topics.ODOMETRY, qos=_all_samples_qos())
    status = test_node.collect(FlightStatus, topics.FLIGHT_STATUS, qos=latched_qos())
    test_node.wait_for_publishers(topics.ODOMETRY)   # volatile: the t = 0 sample needs a matched reader
    pub_p = test_node.publisher(ControlProfile, topics.PLAN_CONTROL_PROFILE, latched_qos())
    pub_w = test_node.publisher(Waypoints, topics.PLAN_WAYPOINTS, latched_qos())   # destroyed by the fixture
    first, second = ((pub_p, prof), (pub_w, wp)) if profile_first else ((pub_w, wp), (pub_p, prof))
    first[0].publish(first[1])
    # the second only once the plant has taken the first (its log line), not after a guessed time
    proc.wait_for_output('control profile received; waiting for its plan' if profile_first
                         else 'plan received; waiting for its control profile', timeout=60.0)
    second[0].publish(second[1])
    proc.wait_for_output('with 6-DoF feed-forward', timeout=60.0)
    done = test_node.next(status, 120.0, 'complete status', lambda m: m.state == 'complete')
    assert 'PID tracking only' not in proc.output()
    assert done.saturation_time_s == 0.0 and len(done.rotor_saturation_time_s) == 4
    samples = [m for m in _drain(odom, t_end=scn.horizon_s) if _stamp_t(m) >= 0.0]
    t = np.array([_stamp_t(m) for m in samples])
    xs = np.array([_odom_state(m) for m in samples])
    truth = _profile_solve_ivp(prof, t)
    _assert_every_sample(t, scn.horizon_s)
    assert np.hypot(*(xs[:, :2] - truth[:, :2]).T).max() < 0.01


def _synthetic_plan(scheme, stamp_sec):
    """A cheap plan of each scheme as the planner would publish it (no planning): P0 a straight
    line (model 'none'), P1 an accelerating arc with a 3-DoF profile, P2 a 6-DoF profile rollout."""
    from isac_msgs.msg import ControlProfile, Waypoints
    if scheme == 'P2':
        _, prof, wp, _ = make_plan(stamp_sec)
        return prof, wp
    t = np.linspace(0.0, 4.0, 401)
    p0, v0 = np.array([450.0, 525.0]), np.array([-6.0, -12.0])
    if scheme == 'P0':
        pos, vel, acc = p0 + t[:, None] * v0, np.repeat(v0[None], len(t), 0), np.zeros((len(t), 2))
        prof = ControlProfile(model='none', slot_times=[0.0, 2.0, 4.0], num_controls=0, values=[],
                              initial_state=[*p0, *v0], integration_step_s=0.01)
    else:
        a0 = np.array([2.0, 3.5])           # constant acceleration from the initial velocity
        pos = p0 + t[:, None] * v0 + 0.5 * t[:, None] ** 2 * a0
        vel, acc = v0 + t[:, None] * a0, np.repeat(a0[None], len(t), 0)
        prof = ControlProfile(model='3dof', slot_times=[0.0, 2.0, 4.0], num_controls=2,
                              values=[0.3, 1.0, 0.3, 1.0], initial_state=[*p0, *v0], integration_step_s=0.01)
    wp = Waypoints(scheme=scheme, t=t.tolist(), position=[Point(x=a, y=b, z=100.0) for a, b in pos],
                   velocity=[Vector3(x=a, y=b) for a, b in vel], acceleration=[Vector3(x=a, y=b) for a, b in acc],
                   attitude=[Vector3() for _ in t])
    prof.header.stamp.sec = wp.header.stamp.sec = stamp_sec
    return prof, wp


@pytest.mark.parametrize('scheme', ['P0', 'P1', 'P2'])
def test_each_flight_starts_in_its_plans_initial_state(graph, test_node, scheme):
    from isac_common import topics
    from isac_common.vehicle import VehicleParams
    from isac_msgs.msg import ControlProfile, FlightStatus, Waypoints
    from nav_msgs.msg import Odometry
    from uav_dynamics_sim.models import SixDofModel
    prof, wp = _synthetic_plan(scheme, stamp_sec=11 + ['P0', 'P1', 'P2'].index(scheme))   # one plan id each
    proc = start_plant(graph, real_time_factor=4.0)
    odom = test_node.collect(Odometry, topics.ODOMETRY, qos=1000)
    status = test_node.collect(FlightStatus, topics.FLIGHT_STATUS, qos=latched_qos())
    pub_p = test_node.publisher(ControlProfile, topics.PLAN_CONTROL_PROFILE, latched_qos())
    pub_w = test_node.publisher(Waypoints, topics.PLAN_WAYPOINTS, latched_qos())   # destroyed by the fixture
    pub_w.publish(wp)
    pub_p.publish(prof)
    test_node.next(status, 120.0, 'complete status', lambda m: m.state == 'complete')
    assert ('with 6-DoF feed-forward' in proc.output()) == (scheme == 'P2')
    first = min(_drain(odom), key=_stamp_t)
    assert _stamp_t(first) == pytest.approx(0.0, abs=1e-9)
    x0 = _odom_state(first)
    if scheme == 'P2':                                # the 6-DoF plan's own state (33)
        np.testing.assert_allclose(x0, prof.initial_state, rtol=0, atol=1e-9)
    else:                                             # position, velocity of the plan ...
        np.testing.assert_allclose(x0[:4], prof.initial_state, rtol=0, atol=1e-9)
        # ... and an attitude whose (36) acceleration is the plan's initial acceleration
        a = SixDofModel(VehicleParams()).f(x0, np.zeros(3))[2:4]
        np.testing.assert_allclose(a, [wp.acceleration[0].x, wp.acceleration[0].y], atol=1e-6)
        assert abs(x0[4]) + abs(x0[5]) > 0.05         # not level: drag and acceleration need tilt


def test_real_time_factor_applies_to_a_running_flight(graph, test_node):
    """At 0.02x real time the 10 s plan would take 500 wall s; set to 0 (as fast as possible)
    mid-flight it completes well within the test's timeout.  Read-only parameters are refused."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from isac_common import topics
    from isac_msgs.msg import ControlProfile, FlightStatus, Waypoints

    def set_param(name, value):
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        res = test_node.call(SetParameters, '/plant/set_parameters',
                             SetParameters.Request(parameters=[Parameter(name=name, value=v)]))
        return res.results[0]

    scn, prof, wp, _ = make_plan(stamp_sec=21)
    start_plant(graph, real_time_factor=0.02)
    status = test_node.collect(FlightStatus, topics.FLIGHT_STATUS, qos=latched_qos())
    pub_p = test_node.publisher(ControlProfile, topics.PLAN_CONTROL_PROFILE, latched_qos())
    pub_w = test_node.publisher(Waypoints, topics.PLAN_WAYPOINTS, latched_qos())   # destroyed by the fixture
    pub_p.publish(prof)
    pub_w.publish(wp)
    test_node.next(status, 60.0, 'flying status', lambda m: m.state == 'flying')
    assert not set_param('real_time_factor', -1.0).successful
    assert not set_param('physics_rate_hz', 100.0).successful          # read-only
    assert set_param('real_time_factor', 0.0).successful
    done = test_node.next(status, 240.0, 'complete status', lambda m: m.state == 'complete')
    assert done.t == pytest.approx(scn.horizon_s)
