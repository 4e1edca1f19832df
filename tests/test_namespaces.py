"""Two missions side by side in ONE ROS domain under different namespaces (`isac mission
--namespace`): both fly to the end, each bag holds only its own namespace's topics with every
sample of its flight, and neither plant flew the other's plan (the two scenarios have different
goals, so their plans end 41 m apart, and so do the two flights). One graph is served live
(`--live`): its live view serves only its own namespace's topics."""
from __future__ import annotations

import json
import math
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import yaml

from foxglove_ws import FoxgloveClient
from graph import isac_env
from mission_run import FAST, ISAC

ROOT_LAYOUT = Path(__file__).resolve().parents[1] / 'docs' / 'foxglove' / 'isac-mission.json'
GOAL_B = (540.0, 485.0)   # quick's goal is (550, 525): 41 m away, the same flight length roughly


def _bag(path):
    """{topic: [messages]} of a bag, decoded with its own definitions."""
    from rosbags.highlevel import AnyReader
    out: dict = {}
    with AnyReader([path]) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def test_two_namespaced_missions_share_a_domain_without_crossing(tmp_path, shared_plan_cache):
    from isac_analysis.bag_io import bag_metadata
    from isac_analysis.provenance import RECORD
    from isac_common import topics
    from isac_common.scenario import load_scenario
    from isac_common.simtime import plan_time
    quick = load_scenario('quick').to_dict()
    other = dict(quick, name='quick_b', goal=list(GOAL_B))
    scn_b = tmp_path / 'quick_b.yaml'
    scn_b.write_text(yaml.safe_dump(other))
    # FAST: /uav1's plan is the shared cache's quick P0 plan (the flight tests'); /uav2's goal differs
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({**FAST, 'plant': {'ros__parameters': {'lock_step_timeout_s': 3000.0}}}))
    domain = os.environ['ROS_DOMAIN_ID']   # the same domain for both, given explicitly
    runs = {'/uav1': ('quick', quick['goal'], '11'), '/fleet/uav2': (str(scn_b), list(GOAL_B), '22')}
    procs = {}
    for ns, (scenario, _goal, seed) in runs.items():
        out = tmp_path / ns.strip('/').replace('/', '_')
        live = ['--live', '--port', '0'] if ns == '/uav1' else []   # the live view of one graph, below
        procs[ns] = (out, subprocess.Popen(
            [ISAC, 'mission', '--scenario', scenario, '--scheme', 'P0', '--params', str(params), '--seed', seed,
             '--namespace', ns, '--domain', domain, '--out', str(out), '--no-figures', *live,
             '--plan-cache', str(shared_plan_cache)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=isac_env()))
    try:
        # the live view of /uav1 (started under the graph's namespace): every ROS channel it serves is
        # /uav1's, and /uav1's odometry reaches a Foxglove client
        out1, proc1 = procs['/uav1']
        head = []
        for line in proc1.stdout:
            head.append(line)
            url = re.search(r'\[mission\] live view: ws://127\.0\.0\.1:(\d+)', line)
            if url:
                break
        assert url, ''.join(head)
        client = FoxgloveClient('127.0.0.1', int(url.group(1)))
        client.connect()
        client.sock.settimeout(900.0)     # planning comes first: minutes on a loaded machine
        client.wait_channels(['/uav1/uav/odometry', '/uav1/isac/live/scene'], 60)
        assert all(c['topic'].startswith('/uav1/') for c in client.channels.values()), client.channels
        client.subscribe(['/uav1/uav/odometry'])
        got = None
        while got is None:
            got = client.poll()
        client.close()
        results = {}
        for ns, (out, proc) in procs.items():
            stdout, stderr = proc.communicate(timeout=1800)
            results[ns] = (out, proc.returncode, (''.join(head) if ns == '/uav1' else '') + stdout, stderr)
    finally:
        for _o, p in procs.values():
            if p.poll() is None:
                p.kill()
    for ns, (out, code, stdout, stderr) in results.items():
        # 0 done, 3 flown to the end with a bound missed: either way the flight is complete
        assert code in (0, 3), f'{ns}: exit {code}\n{stdout[-3000:]}\n{stderr[-3000:]}'

    flights, plans = {}, {}
    for ns, (out, _code, _stdout, _stderr) in results.items():
        scenario, goal, _seed = runs[ns]
        msgs = _bag(out / 'bag')
        # only this graph's topics, every mission topic of the table among them
        assert all(t.startswith(ns + '/') for t in msgs), (ns, sorted(msgs))
        own = {ns + '/' + t.name for t in topics.MISSION_TOPICS}
        assert own <= set(msgs) <= own | {ns + '/' + topics.MARKERS}, sorted(msgs)
        assert bag_metadata(out / 'bag', RECORD)['namespace'] == ns
        # every 100 Hz sample of the 10 s flight (plus t = 0) and one gain / rate per sample: as a
        # mission flown alone records (tests/test_mission.py); a second plant's clock or odometry
        # on the same names would add to these
        n = {t: len(msgs.get(ns + '/' + t, [])) for t in (topics.ODOMETRY, topics.BEAM_PATTERN_GAIN,
                                                         topics.COMM_RATES, topics.CONTROL, topics.BEAMFORMING)}
        assert n == {topics.ODOMETRY: 1001, topics.BEAM_PATTERN_GAIN: 1001, topics.COMM_RATES: 1001,
                     topics.CONTROL: 1000, topics.BEAMFORMING: 10}, (ns, n)
        assert len(msgs[ns + '/' + topics.SCENARIO]) == 1
        sc = msgs[ns + '/' + topics.SCENARIO][0]
        assert (sc.goal.x, sc.goal.y) == tuple(goal)
        wp_msg = msgs[ns + '/' + topics.PLAN_WAYPOINTS][-1]
        wp = wp_msg.position[-1]
        assert math.hypot(wp.x - goal[0], wp.y - goal[1]) < 1e-6      # the graph's own plan ends at its goal
        plans[ns] = (np.array(wp_msg.t), np.array([(q.x, q.y) for q in wp_msg.position]))
        flights[ns] = (np.array([plan_time(o.header.stamp) for o in msgs[ns + '/' + topics.ODOMETRY]]),
                       np.array([(o.pose.pose.position.x, o.pose.pose.position.y)
                                 for o in msgs[ns + '/' + topics.ODOMETRY]]))
        # the analysis read the namespaced bag by itself (the provenance names the namespace)
        m = json.loads((out / 'metrics.json').read_text())
        assert m['scenario'] == ('quick' if scenario == 'quick' else 'quick_b') and m['scheme'] == 'P0'
        assert m['message_counts'][ns + '/' + topics.ODOMETRY] == 1001

    # the plans differ (their ends 41 m apart) and so do the flights, as the plans do: each ends
    # nearer its own goal than the other graph's, and the two flights' ends lie apart as the two
    # goals do. (P0's model-free plan is tracked loosely, its final error is 15-25 m, so the test
    # compares the two flights rather than a flight with its plan.) A plant that flew the other
    # graph's plan would end beside the other flight.
    (a, b) = runs
    goals = {ns: np.asarray(runs[ns][1], float) for ns in runs}
    ends = {ns: flights[ns][1][-1] for ns in runs}
    assert np.hypot(*(plans[a][1][-1] - plans[b][1][-1])) > 40.0
    for ns, other in ((a, b), (b, a)):
        own, far = np.hypot(*(ends[ns] - goals[ns])), np.hypot(*(ends[ns] - goals[other]))
        assert own < 0.75 * far, (ns, ends[ns], own, far)
    apart = (ends[a] - ends[b]) - (goals[a] - goals[b])
    assert np.hypot(*apart) < 0.5 * np.hypot(*(goals[a] - goals[b])), (ends, goals)

    # the Foxglove layout of a namespaced graph (`isac layout --namespace`) plots that graph's bag:
    # every series names /uav1's topics and the margin, rates and speed give >= 100 points in the
    # bag's time range; the root layout names none of them
    from bag_records import bag_info
    from foxglove_paths import plot_series, series_points
    from mission_run import run_isac
    out1 = results['/uav1'][0]
    info = bag_info(out1 / 'bag')
    t0 = info['starting_time']['nanoseconds_since_epoch']
    t1 = t0 + info['duration']['nanoseconds']
    (mcap,) = list((out1 / 'bag').glob('*.mcap'))
    for ns in ('/uav1', 'uav1'):
        r = run_isac('layout', str(tmp_path / 'layout.json'), '--namespace', ns, timeout=120)
        assert r.returncode == 0, r.stderr
        layout = json.loads((tmp_path / 'layout.json').read_text())
        series = [s for _p, _t, s in plot_series(layout)]
        assert series and all(s['value'].startswith('/uav1/') for s in series), series
        counts = {s['value']: series_points(mcap, s, t0, t1) for s in series}
        for path in (['/uav1/isac/sensing/beam_pattern_gain.min_margin_db', '/uav1/uav/odometry.twist.twist.linear.@norm']
                     + [f'/uav1/isac/comm/rates.user_rates[{m}]' for m in range(8)]):
            assert counts.get(path, 0) >= 100, (path, counts.get(path))
    root = json.loads(ROOT_LAYOUT.read_text())
    assert all(series_points(mcap, s, t0, t1) == 0 for _p, _t, s in plot_series(root))
    bad = run_isac('layout', str(tmp_path / 'bad.json'), '--namespace', '/uav/x', timeout=120)
    assert bad.returncode == 2 and not (tmp_path / 'bad.json').exists(), bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1, bad.stderr
