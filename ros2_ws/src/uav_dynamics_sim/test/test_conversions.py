"""The plant's plan intake without a graph: pairing by stamp, the flight and start state a plan
defines, and the saturated model's identity with (36) while no rotor clamps."""
import math

import numpy as np
import pytest

from isac_common.plan import plan_from_messages
from uav_dynamics_sim.controller import TrackerGains
from uav_dynamics_sim.conversions import euler_to_quaternion, flight_from_plan, profile_matches, validate_profile
from uav_dynamics_sim.models import SaturatedSixDofModel, SixDofModel

from uds_test_helpers import P2_X0, random_6dof_states

msg = pytest.importorskip('isac_msgs.msg', reason='isac_msgs not built (run make setup)')
geo = pytest.importorskip('geometry_msgs.msg')


def _waypoints(t, pos, vel, acc, stamp=5):
    wp = msg.Waypoints(scheme='P1', t=list(t), position=[geo.Point(x=a, y=b, z=100.0) for a, b in pos],
                       velocity=[geo.Vector3(x=a, y=b) for a, b in vel],
                       acceleration=[geo.Vector3(x=a, y=b) for a, b in acc], attitude=[geo.Vector3() for _ in t])
    wp.header.stamp.sec = stamp
    return wp


def test_profile_pairs_with_waypoints_by_stamp():
    wp = _waypoints([0.0, 1.0], [(0, 0), (1, 0)], [(1, 0), (1, 0)], [(0, 0), (0, 0)], stamp=5)
    prof = msg.ControlProfile(model='none')
    prof.header.stamp.sec = 5
    assert profile_matches(prof, wp)
    prof.header.stamp.nanosec = 1
    assert not profile_matches(prof, wp) and not profile_matches(None, wp)
    assert 'not' in validate_profile(msg.ControlProfile(model='7dof'))


def test_3dof_plan_starts_trimmed_for_its_initial_acceleration(params):
    t = np.linspace(0.0, 2.0, 201)
    v0, a0 = np.array([-6.0, -12.0]), np.array([2.0, 3.5])
    pos = np.array([450.0, 525.0]) + t[:, None] * v0 + 0.5 * t[:, None] ** 2 * a0
    wp = _waypoints(t, pos, v0 + t[:, None] * a0, np.repeat(a0[None], len(t), 0))
    prof = msg.ControlProfile(model='3dof', slot_times=[0.0, 2.0], num_controls=2, values=[0.3, 1.0],
                              initial_state=[450.0, 525.0, -6.0, -12.0])
    prof.header.stamp.sec = 5
    fl = flight_from_plan(plan_from_messages(wp, prof), params, TrackerGains())
    assert not fl.feedforward and fl.horizon_s == pytest.approx(2.0)
    np.testing.assert_array_equal(fl.x0[:4], prof.initial_state)
    np.testing.assert_allclose(SixDofModel(params).f(fl.x0, np.zeros(3))[2:4], a0, atol=1e-9)


def test_6dof_profile_flies_feedforward_from_its_state(params):
    from uav_dynamics_sim.reference import plan_from_profile
    st, U = np.arange(5) * 0.5, np.zeros((4, 3))
    _, ref = plan_from_profile(st, U, P2_X0, params)
    d = ref.data
    wp = _waypoints(ref.t, d[:, 0:2], d[:, 2:4], d[:, 4:6])
    prof = msg.ControlProfile(model='6dof', slot_times=st.tolist(), num_controls=3, values=U.ravel().tolist(),
                              initial_state=P2_X0.tolist(), integration_step_s=0.01)
    prof.header.stamp.sec = 5
    fl = flight_from_plan(plan_from_messages(wp, prof), params, TrackerGains())
    assert fl.feedforward
    np.testing.assert_array_equal(fl.x0, P2_X0)
    assert not flight_from_plan(plan_from_messages(wp, prof), params, TrackerGains(), use_feedforward=False).feedforward


def test_saturated_model_equals_36_while_no_rotor_clamps(params):
    x, u = random_6dof_states(np.random.default_rng(5), 64)
    x[:, 4:6] *= 0.5                                   # moderate tilts: every xi_i^2 inside [0, xi_max^2]
    u *= 0.3
    s = SixDofModel(params).rotor_speeds_squared(x, u)
    assert s.min() > 0 and s.max() < params.max_rotor_speed_squared
    np.testing.assert_array_equal(SaturatedSixDofModel(params).f(x, u), SixDofModel(params).f(x, u))
    np.testing.assert_array_equal(SaturatedSixDofModel(params).f(x, u, backend='numba'),
                                  SixDofModel(params).f(x, u, backend='numba'))


def test_quaternion_of_euler_angles():
    r, p, y = 0.3, -0.2, 1.1
    qx, qy, qz, qw = euler_to_quaternion(r, p, y)
    assert math.isclose(qx * qx + qy * qy + qz * qz + qw * qw, 1.0)
    assert math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz)) == pytest.approx(y)
    assert math.asin(2 * (qw * qy - qz * qx)) == pytest.approx(p)


def test_state_from_odometry_reads_a_hand_built_odometry_and_inverts_odometry_msg():
    """The one odometry -> state: a hand-built nav_msgs/Odometry (yaw 90 deg: q = (0, 0, sin 45, cos 45),
    no roll or pitch) gives the 6-DoF state (33) entry by entry and the 3-DoF state its first four;
    the plant's own odometry_msg of a tilted state reads back to that state."""
    nav = pytest.importorskip('nav_msgs.msg')
    from uav_dynamics_sim.conversions import odometry_msg, stamp, state_from_odometry
    odom = nav.Odometry()
    odom.pose.pose.position.x, odom.pose.pose.position.y, odom.pose.pose.position.z = 12.0, -3.5, 100.0
    h = math.sqrt(0.5)
    o = odom.pose.pose.orientation
    o.x, o.y, o.z, o.w = 0.0, 0.0, h, h
    tw = odom.twist.twist
    tw.linear.x, tw.linear.y, tw.linear.z = 2.0, -1.0, 9.0       # z is no state entry
    tw.angular.x, tw.angular.y, tw.angular.z = 0.01, -0.02, 0.3
    np.testing.assert_allclose(state_from_odometry('6dof', odom),
                               [12.0, -3.5, 2.0, -1.0, 0.0, 0.0, math.pi / 2, 0.01, -0.02, 0.3], atol=1e-12)
    assert state_from_odometry('3dof', odom).tolist() == [12.0, -3.5, 2.0, -1.0]
    x = np.array([410.0, -25.0, 3.0, -4.0, 0.2, -0.15, 0.7, 0.01, -0.02, 0.03])
    back = odometry_msg(x, stamp(1.5), 100.0)
    np.testing.assert_allclose(state_from_odometry('6dof', back), x, atol=1e-12)
    np.testing.assert_allclose(state_from_odometry('3dof', back), x[:4], atol=0)
