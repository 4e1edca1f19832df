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
    from uav_dynamics_sim.tracker import plan_from_profile
    scn = load_scenario('quick')
    P = scn.num_slots
    slot_times = np.linspace(0.0, scn.horizon_s, P + 1)
    rng = np.random.default_rng(3)
    values = rng.uniform(-1, 1, (P, 3)) * np.array([20.0, 20.0, 200.0])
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


def start_plant(graph, **params):
    base = {'scenario': 'quick', 'real_time_factor': 10.0}
    base.update(params)
    return graph.run_node('plant', 'uav_dynamics_sim', 'plant', node_name='plant', params=base,
                          ready_nodes=['plant'], ready_topics=['/uav/odometry', '/uav/flight_status'])


def test_plant_flies_a_plan_with_feedforward(graph, test_node):
    from isac_msgs.msg import ControlProfile, FlightStatus, Waypoints
    from nav_msgs.msg import Odometry
    scn, prof, wp, ref = make_plan()
    start_plant(graph)
    odom = test_node.collect(Odometry, '/uav/odometry', qos=1000)
    status = test_node.collect(FlightStatus, '/uav/flight_status', qos=latched_qos())
    pub_p = test_node.publisher(ControlProfile, '/isac/plan/control_profile', latched_qos())
    pub_w = test_node.publisher(Waypoints, '/isac/plan/waypoints', latched_qos())
    pub_p.publish(prof)
    pub_w.publish(wp)
    done = test_node.next(status, 60.0, 'complete status', lambda m: m.state == 'complete')
    assert abs(done.t - scn.horizon_s) < 1e-6
    final = ref.data[-1, :2]
    assert done.final_position_error_m == pytest.approx(float(np.hypot(*(final - scn.goal))), abs=0.01)
    samples = []
    while not odom.empty():
        samples.append(odom.get())
    assert len(samples) >= 0.9 * scn.horizon_s * 100
    # Feed-forward replay of the planner's own rollout: the flown path is the plan (< 1 cm).
    errs = []
    for m in samples:
        t = m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec - 1.0
        p = ref.sample(t)
        errs.append(math.hypot(m.pose.pose.position.x - p[0], m.pose.pose.position.y - p[1]))
    assert max(errs) < 0.01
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
