"""Graph tests of the planner node: progress on /isac/planner/status while it plans through
the beamformer service, a latched plan a late subscriber still receives, the ~/plan trigger,
and a clear failure status when the beamformer is absent."""
import time

import numpy as np
import pytest

from graph import latched_qos


def test_planner_with_beamformer_latched_plan_for_late_subscriber(graph, test_node):
    from isac_common.scenario import load_scenario
    from isac_msgs.msg import BeamformingSchedule, ControlProfile, PlannerStatus, Scenario, Waypoints
    from nav_msgs.msg import Path
    from std_srvs.srv import Trigger
    scn = load_scenario('quick')
    status = test_node.collect(PlannerStatus, '/isac/planner/status', qos=500)
    # The planner starts first: it waits for the beamformer service, so it is planning (busy)
    # for certain while the trigger is called, however fast or slow the machine is.
    planner = graph.run_node('planner', 'isac_planner', 'planner', node_name='planner',
                             params={'scenario': 'quick', 'scheme': 'P0', 'max_outer_iterations': 1,
                                     'service_timeout_s': 600.0},
                             ready_nodes=['planner'], ready_services=['/planner/plan'], timeout=120.0)
    planner.wait_for_output('waiting up to 600 s for /isac_beamformer/solve', timeout=120.0)
    busy = test_node.call(Trigger, '/planner/plan', Trigger.Request())
    assert not busy.success and busy.message == 'already planning'
    graph.run_node('beamformer', 'isac_beamformer', 'beamformer', node_name='isac_beamformer',
                   params={'scenario': 'quick'}, ready_services=['/isac_beamformer/solve'], timeout=120.0)
    first = test_node.next(status, 600.0, 'planner status')   # after the first beamforming round
    assert first.scheme == 'P0'
    done = test_node.next(status, 600.0, 'done status', lambda m: m.phase in ('done', 'failed'))
    assert done.phase == 'done', done.message
    assert np.isfinite(done.avg_rate) and done.avg_rate > 0
    planner.wait_for_output('plan P0 published', timeout=30.0)
    # late-joining subscribers: the plan is latched (transient_local)
    wp = test_node.wait_for_message(Waypoints, '/isac/plan/waypoints', 20.0, latched_qos())
    prof = test_node.wait_for_message(ControlProfile, '/isac/plan/control_profile', 20.0, latched_qos())
    path = test_node.wait_for_message(Path, '/isac/plan/path', 20.0, latched_qos())
    sched = test_node.wait_for_message(BeamformingSchedule, '/isac/plan/beamforming', 20.0, latched_qos())
    scen = test_node.wait_for_message(Scenario, '/isac/scenario', 20.0, latched_qos())
    assert wp.scheme == 'P0' and prof.model == 'none' and wp.header.stamp == prof.header.stamp
    assert (wp.position[0].x, wp.position[0].y) == pytest.approx(tuple(scn.start))
    assert np.hypot(wp.position[-1].x - scn.goal[0], wp.position[-1].y - scn.goal[1]) < 0.5
    assert wp.t[0] == 0.0 and wp.t[-1] == pytest.approx(scn.horizon_s)
    assert len(path.poses) == len(wp.position)
    assert len(sched.slots) == scn.num_slots and [s.slot for s in sched.slots] == list(range(scn.num_slots))
    assert scen.num_slots == scn.num_slots and len(scen.targets) == scn.num_targets


def test_planner_without_beamformer_fails_with_a_status(graph, test_node):
    from isac_msgs.msg import PlannerStatus
    from std_srvs.srv import Trigger
    status = test_node.collect(PlannerStatus, '/isac/planner/status', qos=100)
    # Planned on the trigger, once this reader has matched the status writer: the status is
    # volatile, and an autostarted plan fails after service_timeout_s, which on a loaded machine
    # can come before discovery has matched the two (a CI run lost the one failed status).
    planner = graph.run_node('planner', 'isac_planner', 'planner', node_name='planner',
                             params={'scenario': 'quick', 'scheme': 'P1', 'service_timeout_s': 2.0,
                                     'autostart': False},
                             ready_nodes=['planner'], ready_services=['/planner/plan'], timeout=60.0)
    test_node.wait_for_publishers('/isac/planner/status', timeout=60.0)
    started = test_node.call(Trigger, '/planner/plan', Trigger.Request())
    assert started.success, started.message
    failed = test_node.next(status, 120.0, 'failed status', lambda m: m.phase == 'failed')
    assert '/isac_beamformer/solve' in failed.message and 'not available' in failed.message
    planner.wait_for_output('waiting up to 2 s for /isac_beamformer/solve', timeout=10.0)
    assert planner.returncode is None   # the node keeps running after a failed plan


def test_planner_serves_only_once_its_named_status_readers_matched(graph, test_node):
    """A mission's recorder must not miss a status: with ``await_status_readers`` the planner serves
    (and publishes) only once the named nodes read isac/planner/status; a reader that never comes is
    waited for at most service_timeout_s, then warned about, and the planner serves anyway."""
    from isac_msgs.msg import PlannerStatus
    from isac_msgs.srv import AddSensingTask
    planner = graph.run_node('planner', 'isac_planner', 'planner', node_name='planner',
                             params={'scenario': 'quick', 'autostart': False, 'service_timeout_s': 600.0,
                                     'await_status_readers': 'graph_test_node'},
                             ready_nodes=['planner'], timeout=120.0)
    planner.wait_for_output('for readers of isac/planner/status: graph_test_node', timeout=120.0)
    deadline = time.monotonic() + 60.0      # the planner's status writer is in the graph (created before the wait)
    while test_node.node.count_publishers('/isac/planner/status') < 1:
        assert time.monotonic() < deadline, 'the planner\'s status writer was never discovered'
        time.sleep(0.05)
    assert 'planner ready' not in planner.output()          # this node reads nothing yet: still waiting
    assert '/isac/sensing/add_task' not in dict(test_node.node.get_service_names_and_types())
    status = test_node.collect(PlannerStatus, '/isac/planner/status', qos=100)
    planner.wait_for_output('planner ready', timeout=120.0)
    assert 'not matched' not in planner.output()
    req = AddSensingTask.Request(task_id=5, size_x_m=16.0, size_y_m=8.0, gain_threshold_dbm=-30.0, end_s=5.0)
    req.center.x, req.center.y = float('nan'), 0.0
    r = test_node.call(AddSensingTask, '/isac/sensing/add_task', req, timeout=60.0)
    assert not r.accepted and 'finite' in r.reason, r.reason
    refused = test_node.next(status, 60.0, 'refusal status',
                             lambda m: m.phase == 'sensing_task' and m.replan_outcome == 'refused')
    assert refused.outer_iteration == 5 and 'finite' in refused.message
    graph.shutdown()
    lonely = graph.run_node('planner2', 'isac_planner', 'planner', node_name='planner',
                            params={'scenario': 'quick', 'autostart': False, 'service_timeout_s': 2.0,
                                    'await_status_readers': 'nobody_reads'},
                            ready_nodes=['planner'], ready_services=['/isac/sensing/add_task'], timeout=120.0)
    lonely.wait_for_output('planner ready', timeout=60.0)
    assert 'readers of isac/planner/status not matched: nobody_reads' in lonely.output()
