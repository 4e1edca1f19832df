"""Hostile messages injected into a whole mission while it plans and flies (the per-node
hostile-input tests are in test_hostile.py; this one is its own module so that a parallel test
process runs it beside them)."""
from __future__ import annotations

import math
import subprocess

import numpy as np
import yaml

from graph import ISAC, ROOT, latched_qos
from hostile_messages import hostile_beams, odometry as _odometry, slot_msg as _slot_msg, wait_matched


def test_mission_with_hostile_messages_injected_completes(test_node, tmp_path):
    """Hostile messages on the mission's topics while it plans and flies: every node drops
    them (one log line each) and the mission completes with a readable, analysed bag."""
    from isac_msgs.msg import BeamformingSchedule, ControlProfile, PlannerStatus, SlotBeamforming
    from nav_msgs.msg import Odometry
    from isac_common.scenario import load_scenario
    from graph import isac_env
    scn = load_scenario('quick')
    pf = tmp_path / 'fast.yaml'
    pf.write_text(yaml.safe_dump({'planner': {'ros__parameters': {'max_outer_iterations': 1}}}))
    out = tmp_path / 'run'
    proc = subprocess.Popen([ISAC, 'mission', '--scenario', 'quick', '--scheme', 'P2', '--params', str(pf),
                             '--out', str(out), '--no-figures'], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=isac_env(), cwd=str(ROOT))
    pubs = []
    try:
        def pub(msg_type, topic, qos=50):
            p = test_node.publisher(msg_type, topic, qos)
            pubs.append(p)
            return p
        odom = pub(Odometry, '/uav/odometry')
        beams = pub(SlotBeamforming, '/isac/beamforming')
        status = pub(PlannerStatus, '/isac/planner/status')
        plan = pub(BeamformingSchedule, '/isac/plan/beamforming', latched_qos())
        profile = pub(ControlProfile, '/isac/plan/control_profile', latched_qos())
        # the beamformer, the monitor and the recorder take odometry and beams: matched before sending
        wait_matched(test_node, odom, '/uav/odometry', {'isac_beamformer', 'sensing_monitor', 'recorder'}, proc=proc)
        wait_matched(test_node, beams, '/isac/beamforming', {'sensing_monitor', 'recorder', 'plant'}, proc=proc)
        wait_matched(test_node, profile, '/isac/plan/control_profile', {'plant', 'recorder'}, proc=proc)
        wait_matched(test_node, status, '/isac/planner/status', {'recorder'}, proc=proc)
        rng = np.random.default_rng(5)
        for _ in range(3):
            odom.publish(_odometry(0.0, float('nan'), 525.0))
            for b in hostile_beams(scn)[:3]:
                beams.publish(b)
            status.publish(rng.bytes(120))
            beams.publish(rng.bytes(300))
        nan_slots = [_slot_msg(scn, i, w_real=[float('nan')] * (scn.num_users * scn.num_antennas))
                     for i in range(scn.num_slots)]
        plan.publish(BeamformingSchedule(scheme='P2', slots=nan_slots))
        profile.publish(ControlProfile(model='warp-drive', slot_times=[0.0, 1.0]))
        stdout, stderr = proc.communicate(timeout=1500)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        for p in pubs:
            test_node.node.destroy_publisher(p)
    assert proc.returncode == 0, stdout[-3000:] + stderr[-3000:]
    assert (out / 'metrics.json').exists() and not (out / 'FAILED').exists()
    logs = {p.stem: p.read_text() for p in (out / 'logs').glob('*.log')}
    assert 'dropped a message on /uav/odometry' in logs['isac_beamformer']
    assert 'dropped a message on /isac/beamforming' in logs['sensing_monitor']
    assert 'dropped a message on /uav/odometry' in logs['recorder']
    assert all('Traceback' not in text for text in logs.values())
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag']) as reader:   # nothing hostile was recorded
        for c, _, raw in reader.messages():
            m = reader.deserialize(raw, c.msgtype)
            if c.topic == '/uav/odometry':
                assert math.isfinite(m.pose.pose.position.x)
            elif c.topic == '/isac/plan/beamforming':
                assert all(np.all(np.isfinite(s.w_real)) for s in m.slots)
