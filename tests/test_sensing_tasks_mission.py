"""Sensing tasks at run time (issue 26 items 3 and 5), one quick P1 mission with beams re-solved in
flight (``--beam-mode online``): bad and unreachable requests are refused with their reasons and
change nothing, a task added over the service mid-flight appears on the latched
``isac/sensing/tasks``, the beams in force from its first slot on give the gain (12) at or above its
threshold at every point (recomputed here from the recorded beams and odometry with the test's own
formula), metrics.json reports its coverage, and its removal ends the requirement."""
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml

from graph import isac_env, latched_qos

sys.path.insert(0, str(Path(__file__).resolve().parent / 'helpers'))
from mission_run import ISAC, run_isac  # noqa: E402

TASK = dict(task_id=7, center=(500.0, 560.0), size=(16.0, 8.0), spacing=8.0, dbm=-14.0)


def own_gains(pos_xy: np.ndarray, w: np.ndarray, gd: np.ndarray, pts: np.ndarray, h: float) -> np.ndarray:
    """(12) written out: b_n = exp(i pi n h / d) (vertical half-wavelength ULA), Theta_t = sum_m |b^H w_m|^2 +
    b^H G_d b, Theta_r = Theta_t / d^2 (alpha = 2 in the quick scenario)."""
    out = []
    for q in pts:
        d = math.sqrt((pos_xy[0] - q[0]) ** 2 + (pos_xy[1] - q[1]) ** 2 + h * h)
        b = np.exp(1j * math.pi * np.arange(w.shape[1]) * h / d)
        t = sum(abs(np.vdot(b, w[m])) ** 2 for m in range(w.shape[0])) + np.vdot(b, gd @ b).real
        out.append(t / d ** 2)
    return np.array(out)


def add_request(**over):
    from geometry_msgs.msg import Point
    from isac_msgs.srv import AddSensingTask
    t = dict(TASK, **over)
    return AddSensingTask.Request(task_id=t['task_id'], center=Point(x=t['center'][0], y=t['center'][1]),
                                  size_x_m=t['size'][0], size_y_m=t['size'][1], grid_spacing_m=t['spacing'],
                                  points=t.get('points', []), gain_threshold_dbm=t['dbm'], start_s=0.0, end_s=10.0)


def test_sensing_task_added_served_measured_and_removed(test_node, tmp_path):
    from geometry_msgs.msg import Point
    from isac_msgs.msg import PlannerStatus, SensingTasks, Waypoints
    from isac_msgs.srv import AddSensingTask, RemoveSensingTask
    from nav_msgs.msg import Odometry
    from isac_common.simtime import plan_time
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'planner': {'ros__parameters': {'max_outer_iterations': 1}},
                                      'plant': {'ros__parameters': {'real_time_factor': 1.0}}}))
    out = tmp_path / 'mission'
    tasks_q = test_node.collect(SensingTasks, '/isac/sensing/tasks', qos=latched_qos())
    odo_q = test_node.collect(Odometry, '/uav/odometry', qos=10)
    status_q = test_node.collect(PlannerStatus, '/isac/planner/status', qos=500)
    wp_q = test_node.collect(Waypoints, '/isac/plan/waypoints', qos=latched_qos())
    log = (tmp_path / 'mission.log').open('w')      # a file, not a pipe: nobody reads it during the flight
    mission = subprocess.Popen([ISAC, 'mission', '--scenario', 'quick', '--scheme', 'P1', '--beam-mode', 'online',
                                '--params', str(params), '--out', str(out), '--no-figures', '--seed', '1'],
                               stdout=log, stderr=subprocess.STDOUT, text=True, env=isac_env())
    try:
        first = test_node.next(tasks_q, 300.0, 'task set')
        assert [t.task_id for t in first.tasks] == [0] and len(first.tasks[0].points) == 18
        # bad requests before the flight: refused with their reasons, the node keeps serving
        for over, words in ((dict(center=(math.nan, 560.0)), 'must be finite'),
                            (dict(size=(16.0, 0.0)), 'positive area'),
                            (dict(task_id=0), 'task_id 0'),
                            (dict(size=(0.0, 0.0), points=[Point(x=float(i)) for i in range(10_000)]), '10000 points')):
            r = test_node.call(AddSensingTask, '/isac/sensing/add_task', add_request(**over), timeout=60.0)
            assert not r.accepted and words in r.reason, r.reason
        # an unreachable threshold (0 dBm: above P_max N / H^2 = -2.2 dBm anywhere) through the CLI
        cli = run_isac('service', 'call', '/isac/sensing/add_task', 'isac_msgs/srv/AddSensingTask',
                       '{task_id: 9, center: {x: 560.0, y: 470.0}, size_x_m: 8.0, size_y_m: 8.0, '
                       'gain_threshold_dbm: 0.0, start_s: 0.0, end_s: 10.0}', timeout=120)
        assert cli.returncode == 0 and 'accepted: false' in cli.stdout and 'out of reach' in cli.stdout, cli.stdout + cli.stderr
        # the flight has begun (plan time >= 1 s): the task
        test_node.next(odo_q, 600.0, 'odometry in flight', lambda m: plan_time(m.header.stamp) >= 1.0)
        n_wp = wp_q.qsize()
        r = test_node.call(AddSensingTask, '/isac/sensing/add_task', add_request(), timeout=60.0)
        assert r.accepted, r.reason
        req_s = r.task.request_s
        seen = test_node.next(tasks_q, 60.0, 'task set with task 7', lambda m: 7 in [t.task_id for t in m.tasks])
        assert [t.task_id for t in seen.tasks] == [0, 7] and len(seen.tasks[1].points) == 6   # (16/8 + 1) x (8/8 + 1)
        test_node.next(odo_q, 600.0, 'odometry 4 s after the request',
                       lambda m: plan_time(m.header.stamp) >= req_s + 4.0)
        rm = test_node.call(RemoveSensingTask, '/isac/sensing/remove_task', RemoveSensingTask.Request(task_id=7))
        assert rm.removed, rm.reason
        assert not test_node.call(RemoveSensingTask, '/isac/sensing/remove_task',
                                  RemoveSensingTask.Request(task_id=0)).removed
        after = test_node.next(tasks_q, 60.0, 'task set without task 7', lambda m: 7 not in [t.task_id for t in m.tasks])
        assert [t.task_id for t in after.tasks] == [0]
        mission.wait(timeout=1200)
    finally:
        if mission.poll() is None:
            mission.kill()
        log.close()
    text = (tmp_path / 'mission.log').read_text()
    assert mission.returncode in (0, 3), text[-3000:]
    # the refusals changed nothing: one plan (revision 0) only, and their statuses name the reasons
    assert n_wp <= 1 and wp_q.qsize() == n_wp
    statuses = []
    while not status_q.empty():
        statuses.append(status_q.get())
    refused = {s.outer_iteration: s.message for s in statuses if s.phase == 'sensing_task' and s.replan_outcome == 'refused'}
    assert 9 in refused and 'out of reach' in refused[9]

    # the bag: beams in force per slot, odometry, the task sets; the gains recomputed here
    from rosbags.highlevel import AnyReader
    beams, odo, sets, monitor = {}, [], [], []
    with AnyReader([out / 'bag']) as reader:
        for conn, _t, raw in reader.messages():
            if conn.topic not in ('/isac/beamforming', '/uav/odometry', '/isac/sensing/tasks',
                                  '/isac/sensing/beam_pattern_gain'):
                continue
            m = reader.deserialize(raw, conn.msgtype)
            if conn.topic == '/isac/beamforming':
                beams[int(m.slot)] = ((np.asarray(m.w_real) + 1j * np.asarray(m.w_imag)).reshape(m.num_users, m.num_antennas),
                                      (np.asarray(m.gd_real) + 1j * np.asarray(m.gd_imag)).reshape(m.num_antennas, m.num_antennas),
                                      m.status)
            elif conn.topic == '/uav/odometry':
                odo.append((plan_time(m.header.stamp), m.pose.pose.position.x, m.pose.pose.position.y))
            elif conn.topic == '/isac/sensing/tasks':
                sets.append((plan_time(m.header.stamp), [k.task_id for k in m.tasks]))
            else:
                monitor.append((plan_time(m.header.stamp), list(m.task_ids)))
    assert [ids for _, ids in sets] == [[0], [0, 7], [0]]          # refusals published no task set
    removed_s = sets[2][0]
    pts = np.array([[p.x, p.y] for p in seen.tasks[1].points])
    th = 10 ** (TASK['dbm'] / 10) * 1e-3
    first_slot = int(math.floor((req_s + 2.0) + 1e-9))             # quick: 1 s slots
    lo, hi = req_s + 2.0, removed_s
    ratios, before = [], []
    for t, x, y in odo:
        s = min(int(math.floor(t + 1e-9)), 9)
        if s not in beams:
            continue
        g = own_gains(np.array([x, y]), beams[s][0], beams[s][1], pts, 100.0)
        if lo - 1e-9 <= t < hi - 1e-9:          # the removal ends the requirement at its stamp
            ratios.append(g.min() / th)
        elif t < req_s - 0.05:
            before.append(g.min() / th)
    assert len(ratios) > 50, len(ratios)
    # from its first slot on, the beams in force serve the task at every point (the design margin covers
    # the measured path), and they did not before it was requested: the task is what made them
    assert min(ratios) >= 1.0, (min(ratios), first_slot)
    assert min(before) < 1.0, min(before)
    # the monitor measured the task's points exactly while it was required
    inside = [ids for t, ids in monitor if lo + 0.01 <= t <= hi - 0.01]
    # after the removal the beams are no longer designed for it: the slot entered then misses it here
    # (so the requirement really ended, it was not met by chance)
    after_gain = [own_gains(np.array([x, y]), beams[min(int(t), 9)][0], beams[min(int(t), 9)][1], pts, 100.0).min() / th
                  for t, x, y in odo if t > hi + 0.5]
    assert inside and all(ids.count(7) == len(pts) for ids in inside)
    assert all(7 not in ids for t, ids in monitor if t > hi + 0.01 or t < lo - 0.01)

    assert after_gain and min(after_gain) < 1.0, min(after_gain or [0])
    metrics = yaml.safe_load((out / 'metrics.json').read_text())
    by_id = {k['task_id']: k for k in metrics['sensing_tasks']['tasks']}
    t7 = by_id[7]
    assert t7['coverage'] == 1.0 and abs(t7['window_s'][1] - removed_s) < 1e-6
    assert abs(t7['window_s'][0] - lo) < 1e-6 and t7['removed_s'] is not None
    assert t7['first_covered_slot'] is not None and t7['first_covered_slot'] <= first_slot
    assert any(r['task_id'] == 9 and 'out of reach' in r['reason'] for r in metrics['sensing_tasks']['refused'])
    assert metrics['sensing_tasks']['answer_time_max_s'] is not None     # reported (wall time: not asserted)
