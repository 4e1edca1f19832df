"""`isac mission --live --port 0` on the quick scenario (P0, the cheapest plan that flies), seen
from outside by Foxglove WebSocket clients written to the protocol (tests/helpers/foxglove_ws.py,
subprotocol foxglove.sdk.v1; no foxglove-sdk in the test): the ROS 2 channels decode with the
advertised ``ros2msg`` text through rosbags, the Foxglove-schema channels with the advertised
protobuf FileDescriptorSet (tests/helpers/protobuf_wire.py), all on sim time; a client that
subscribes to everything and stops reading leaves the flight's pace (sim s per wall s, from the
bag) as in a control mission without a client, loses messages (it finally gets fewer than were
served) and the server counts the overflow; the control run counts none."""
from __future__ import annotations

import json
import queue
import re
import signal
import subprocess
import threading
import time
from pathlib import Path

import pytest
import yaml

from foxglove_ws import FoxgloveClient, ros2msg_typestore, schema_bytes
from graph import isac_env
from mission_run import FAST, ISAC
from protobuf_wire import Descriptors

SIM_START_S = 1.0          # plan time 0 (README: "a stamp s is plan time s - 1.0")
WALL_EPOCH_NS = 10**18     # log times above this are wall clock (2001 onwards), not sim time
BACKLOG = 64               # the SDK's per-client queue in these runs: a stalled client overflows it soon


class Mission:
    """`isac mission --live --port 0` in the background; its stdout lines as they come."""

    def __init__(self, tmp: Path, name: str, plan_cache: Path) -> None:
        # real time (1 sim s per wall s): a pace a loaded machine keeps, so that both runs can show it
        # P0 (model-free) misses p_F by ~20 m on the quick scenario: the flight verdict's bounds are
        # opened (this test is about the live view, not the verdict) so that the mission ends "done"
        params = {**FAST, 'plant': {'ros__parameters': {'real_time_factor': 1.0}},
                  'live': {'ros__parameters': {'message_backlog_size': BACKLOG}},
                  'isac_mission': {'ros__parameters': {'flight_tolerance_m': 1000.0,
                                                       'max_below_threshold_fraction': 1.0,
                                                       'max_saturation_fraction': 1.0}}}
        pf = tmp / f'{name}.yaml'
        pf.write_text(yaml.safe_dump(params))
        self.out = tmp / name
        self.proc = subprocess.Popen(
            [ISAC, 'mission', '--scenario', 'quick', '--scheme', 'P0', '--params', str(pf), '--out', str(self.out),
             '--domain', 'auto', '--live', '--port', '0', '--no-analysis', '--timeout', '900',
             '--plan-cache', str(plan_cache)],   # the live view is tested, not the planning
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=isac_env())
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        for line in self.proc.stdout:
            self.lines.put(line.rstrip('\n'))

    def wait_line(self, pattern: str, timeout: float = 600.0) -> re.Match:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                line = self.lines.get(timeout=1.0)
            except queue.Empty:
                assert self.proc.poll() is None or not self.lines.empty(), '\n'.join(self.seen[-30:])
                continue
            self.seen.append(line)
            m = re.search(pattern, line)
            if m:
                return m
        raise AssertionError(f'no line matching {pattern!r}:\n' + '\n'.join(self.seen[-30:]))

    def stop(self) -> None:
        """On a failed test: stop the mission (it stops its graph in order on SIGINT)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=120)
            except subprocess.TimeoutExpired:
                self.proc.kill()

    def finish(self) -> dict:
        """Wait for a clean end; the live node's counters as the mission echoes them."""
        status = self.wait_line(r'\[mission\] live status (\{.*\})')
        assert self.proc.wait(timeout=300) == 0, '\n'.join(self.seen[-30:])
        return json.loads(status.group(1))


def flight_pace(bag: Path) -> float:
    """Sim seconds per wall second of the recorded flight: odometry header stamps (sim) against
    the recorder's receive times (wall)."""
    from rosbags.highlevel import AnyReader
    sim, wall = [], []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == '/uav/odometry']
        for conn, t, raw in reader.messages(connections=conns):
            s = reader.deserialize(raw, conn.msgtype).header.stamp
            sim.append(s.sec + 1e-9 * s.nanosec)
            wall.append(1e-9 * t)
    assert len(sim) > 100
    return (sim[-1] - sim[0]) / (wall[-1] - wall[0])


def bag_odometry_stamps(bag: Path) -> list[int]:
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == '/uav/odometry']
        return sorted(s.sec * 10**9 + s.nanosec for s in
                      (reader.deserialize(raw, c.msgtype).header.stamp for c, _, raw in reader.messages(connections=conns)))


_STORES: dict[tuple[str, str], object] = {}


def _decode_cdr(channel: dict, payload: bytes):
    """CDR bytes decoded with a typestore built from the channel's advertised ros2msg text only."""
    assert channel['encoding'] == 'cdr' and channel['schemaEncoding'] == 'ros2msg', channel
    key = (channel['schemaName'], channel['schema'])
    if key not in _STORES:
        _STORES[key] = ros2msg_typestore(*key)
    return _STORES[key].deserialize_cdr(payload, channel['schemaName'])


def _sim_ns(stamp: dict) -> int:
    return int(stamp.get('seconds', 0)) * 10**9 + int(stamp.get('nanos', 0))


@pytest.fixture
def start_mission(tmp_path, shared_plan_cache):
    """Start missions; any still running when the test ends (a failure) is stopped."""
    started: list[Mission] = []

    def start(name: str) -> Mission:
        started.append(Mission(tmp_path, name, shared_plan_cache))
        return started[-1]
    yield start
    for m in started:
        m.stop()


def test_live_view_serves_the_flight_on_sim_time_and_a_stalled_client_never_slows_it(start_mission):
    scn = yaml.safe_load((Path(__file__).resolve().parents[1] / 'ros2_ws' / 'src' / 'isac_common' / 'isac_common'
                          / 'scenarios' / 'quick.yaml').read_text())
    horizon_ns = int(scn['horizon_s'] * 1e9)

    # --- run 1: a stalled client (subscribes to everything, never reads) and a reading one ---
    run = start_mission('clients')
    m = run.wait_line(r'\[mission\] live view: ws://127\.0\.0\.1:(\d+)')
    port = int(m.group(1))
    assert port != 0
    stalled = FoxgloveClient('127.0.0.1', port, rcvbuf=4096)
    stalled.connect()
    stalled.wait_channels(['/uav/odometry', '/isac/live/scene', '/isac/live/tf', '/isac/live/status'], 60)
    stalled.subscribe(sorted(c['topic'] for c in stalled.channels.values()))

    reader = FoxgloveClient('127.0.0.1', port)
    reader.connect()
    reader.sock.settimeout(600.0)     # planning comes first: minutes on a loaded machine
    want = ['/uav/odometry', '/isac/live/scene', '/isac/live/tf', '/isac/live/sensing_margin']
    reader.wait_channels(want, 60)
    subs = reader.subscribe(want)
    odo, scenes, tfs, margins = [], [], [], []
    scene_types = Descriptors(schema_bytes(reader.channel('/isac/live/scene')))
    tf_types = Descriptors(schema_bytes(reader.channel('/isac/live/tf')))
    deadline = time.monotonic() + 900
    while not (len(odo) >= 50 and any('users' in s for s in scenes) and len(tfs) >= 50 and margins):
        assert time.monotonic() < deadline, (len(odo), len(scenes), len(tfs), len(margins))
        got = reader.poll()
        if got is None:
            continue
        topic, ch = reader.topic_of(got.subscription), reader.channels[reader.subscriptions[got.subscription]]
        assert got.log_time_ns > WALL_EPOCH_NS      # log time: the wall clock at publish (SDK default)
        if topic == '/uav/odometry':
            odo.append(_decode_cdr(ch, got.payload))
        elif topic == '/isac/live/scene':
            assert ch['encoding'] == 'protobuf' and ch['schemaName'] == 'foxglove.SceneUpdate'
            scenes.append({e['id']: e for e in scene_types.decode('foxglove.SceneUpdate', got.payload)['entities']})
        elif topic == '/isac/live/tf':
            assert ch['encoding'] == 'protobuf' and ch['schemaName'] == 'foxglove.FrameTransform'
            tfs.append(tf_types.decode('foxglove.FrameTransform', got.payload))
        else:
            assert ch['encoding'] == 'json' and ch['schemaEncoding'] == 'jsonschema'
            margins.append(json.loads(got.payload))
    reader.close()   # a client that goes away mid-flight

    # odometry: the CDR as the graph carries it, on sim time within the flight
    for o in odo:
        t = o.header.stamp.sec * 10**9 + o.header.stamp.nanosec
        assert SIM_START_S * 1e9 <= t <= SIM_START_S * 1e9 + horizon_ns + 10**8
        assert o.header.frame_id == 'map'
    stamps = [o.header.stamp.sec * 10**9 + o.header.stamp.nanosec for o in odo]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    # the pose transform: map -> base_link, sim time, the odometry's positions
    by_stamp = {o.header.stamp.sec * 10**9 + o.header.stamp.nanosec: o for o in odo}
    matched = 0
    for tf in tfs:
        assert tf['parent_frame_id'] == 'map' and tf['child_frame_id'] == 'base_link'
        t = _sim_ns(tf['timestamp'])
        assert SIM_START_S * 1e9 <= t <= SIM_START_S * 1e9 + horizon_ns + 10**8
        if t in by_stamp:
            p = by_stamp[t].pose.pose.position
            assert [tf['translation'].get(k, 0.0) for k in 'xyz'] == pytest.approx([p.x, p.y, p.z])
            matched += 1
    assert matched >= 10
    # the scene: one sphere per user at the scenario's positions, one cube per target, sim-time stamps
    scene = next(s for s in reversed(scenes) if 'users' in s)
    users = [v for s in scene['users']['spheres'] for v in (s['pose']['position'].get('x', 0.0),
                                                            s['pose']['position'].get('y', 0.0))]
    assert users == pytest.approx([v for u in scn['users'] for v in u])
    assert len(scene['targets']['cubes']) == len(scn['targets'])
    for e in scene.values():
        assert e['frame_id'] == 'map'
        assert SIM_START_S * 1e9 <= _sim_ns(e['timestamp']) <= SIM_START_S * 1e9 + horizon_ns + 10**8
    # in flight: a line from the UAV to every user and target, and the UAV where its pose transform says
    beams = scene['beams']['lines'][0]['points']
    assert len(beams) == 2 * (len(scn['users']) + len(scn['targets']))
    uav = scene['uav']['cubes'][0]['pose']['position']
    assert [beams[0].get(k, 0.0) for k in 'xyz'] == pytest.approx([uav.get(k, 0.0) for k in 'xyz'])
    assert [beams[1].get(k, 0.0) for k in 'xy'] == pytest.approx(scn['users'][0])
    flown_scenes = [s for s in scenes if 'uav' in s and _sim_ns(s['uav']['timestamp']) in by_stamp]
    assert flown_scenes, 'no scene at a received odometry stamp'
    for s in flown_scenes:   # the UAV drawn at the odometry of the scene's own stamp
        p = by_stamp[_sim_ns(s['uav']['timestamp'])].pose.pose.position
        assert [s['uav']['cubes'][0]['pose']['position'].get(k, 0.0) for k in 'xyz'] == pytest.approx([p.x, p.y, p.z])
    for mg in margins:
        t = mg['header']['stamp']['sec'] * 10**9 + mg['header']['stamp']['nsec']
        assert SIM_START_S * 1e9 <= t <= SIM_START_S * 1e9 + horizon_ns + 10**8
        assert mg['min_margin_db'] == pytest.approx(min(mg['margins_db']), abs=1e-6)

    status_clients = run.finish()
    assert status_clients['client_overflows'] > 0, status_clients
    # the stalled client, subscribed since before the flight, finally reads what reached it (the
    # kernel's buffers): fewer odometry samples than the server served, and all of them the
    # graph's (in the bag)
    received = []
    stalled.sock.settimeout(10.0)
    try:
        while True:
            got = stalled.poll()
            if got is not None and stalled.topic_of(got.subscription) == '/uav/odometry':
                s = _decode_cdr(stalled.channel('/uav/odometry'), got.payload).header.stamp
                received.append(s.sec * 10**9 + s.nanosec)
    except (ConnectionError, OSError):
        pass
    stalled.close()
    in_bag = bag_odometry_stamps(run.out / 'bag')
    assert status_clients['served_by_channel']['/uav/odometry'] == len(in_bag)
    assert received and set(received) <= set(in_bag) and len(received) < len(in_bag), (len(received), len(in_bag))
    pace_clients = flight_pace(run.out / 'bag')

    # --- run 2: the control, no client -------------------------------------------------------
    control = start_mission('control')
    control.wait_line(r'\[mission\] live view: ws://')
    status_control = control.finish()
    assert status_control['client_overflows'] == 0 and status_control['clients'] == 0, status_control
    pace_control = flight_pace(control.out / 'bag')
    print(f'flight pace (sim s / wall s): stalled client {pace_clients:.3f}, control {pace_control:.3f}; '
          f'live status with clients {status_clients}, control {status_control}')
    assert pace_clients == pytest.approx(pace_control, rel=0.15)


@pytest.mark.parametrize('args,says', [
    (['mission', '--live', '--port', '70000'], '--port must be in 0..65535'),
    (['mission', '--port', '9000'], 'use it with --live'),
    (['mission', '--live', '--port', 'abc'], "invalid int value: 'abc'"),
    (['live', '--port', '-1'], '--port must be in 0..65535'),
    (['live', '--namespace', 'a.b'], 'is not a ROS namespace'),
    (['live', '--domain', '999'], '--domain must be in 0..232'),
    (['mission', '--live', '--port', 'TAKEN'], 'cannot listen on 127.0.0.1:'),
    (['live', '--port', 'TAKEN'], 'cannot listen on 127.0.0.1:'),
])
def test_bad_live_arguments_are_one_line_exit_2_before_anything_starts(tmp_path, args, says):
    import socket
    with socket.socket() as busy:
        busy.bind(('127.0.0.1', 0))
        busy.listen()
        args = [str(busy.getsockname()[1]) if a == 'TAKEN' else a for a in args]
        out = tmp_path / 'never'
        extra = ['--scenario', 'quick', '--out', str(out)] if args[0] == 'mission' else []
        r = subprocess.run([ISAC, *args, *extra], capture_output=True, text=True, env=isac_env(), timeout=120)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1 and says in lines[0], r.stderr
    assert lines[0].startswith(f'isac {args[0]}: error: ')
    assert not out.exists()
