#!/usr/bin/env python3
"""Soak: back-to-back quick missions for a given time, beside processes that serve throughout
(issue 29 item 3; docs/BENCHMARKS.md "Soak").

Missions, in a cycle: P1, P2, P1 --online, P0 with a node SIGKILLed mid-flight (the plant and
the beamformer in turn: FAILED, bag readable), P0 SIGINTed mid-flight (bag closed and readable);
cheap planner settings (one Algorithm 1 iteration, short SQP and SCA loops), --domain auto.
Long-lived: a beamformer node (`isac run isac_beamformer beamformer`, its own ROS domain)
answering /isac_beamformer/solve requests from a client node of this process, and a Dask
LocalCluster with one worker process solving small slot problems, both the whole time.

At every mission boundary: RSS, open fds and threads of the beamformer, the Dask worker and this
process (/proc), DDS participants in the beamformer's domain (nodes its graph lists; Fast DDS
shared-memory ports of that domain); after each mission the machine's leftovers: Fast DDS
shared-memory segments new since the mission started that no process holds (/proc/locks), the
mission's domain reservation still held, entries left in the mission's TMPDIR, processes still
running with the mission's output directory on their command line. Every bag is decoded twice
(rosbags and mcap + mcap_ros2, not the product's readers): every message of every topic.

Output: OUT/samples.json, OUT/samples.csv, OUT/missions/; a summary with least-squares slopes per
mission; exit 1 unless RSS grows <= 1 MB, fds and threads <= 0 per mission (after the warm-up)
and every bag reads and every mission ends as expected.

Run: nice -n 19 ./isac exec python bench/soak.py --minutes 60 --out out/soak   (or make soak)
"""
from __future__ import annotations

import csv
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Optional

import yaml

ROOT = Path(__file__).resolve().parents[1]
ISAC = str(ROOT / 'isac')
sys.path.insert(0, str(ROOT / 'tests' / 'helpers'))
from cheap_cells import CHEAP_PARAMS  # noqa: E402  (the tests' cheap mission settings)

from isac_bringup.domains import MAX_DOMAIN_ID, reservation_port, reserve_domain  # noqa: E402
from isac_common.cliargs import ArgumentParser, output_dir_error  # noqa: E402

# (name, mission options, what is done mid-flight, expected exit codes); 3: flown, a bound missed
CYCLE = (('P1', ['--scheme', 'P1'], None, (0, 3)),
         ('P2', ['--scheme', 'P2'], None, (0, 3)),
         ('online', ['--scheme', 'P1', '--online'], None, (0, 3)),
         ('killed', ['--scheme', 'P0'], 'kill', (1,)),
         ('ctrl-c', ['--scheme', 'P0'], 'sigint', (128 + signal.SIGINT,)))
KILL_TARGETS = ('plant', 'isac_beamformer')   # alternately, one per killed mission
EXECUTABLE = {'plant': '/uav_dynamics_sim/plant', 'isac_beamformer': '/isac_beamformer/beamformer'}
SHM_PREFIXES = ('fastdds_', 'fastrtps_', 'fast_datasharing', 'sem.fastdds_', 'sem.fastrtps_')
RSS_MB_PER_MISSION = 1.0      # the acceptance: growth per mission at most this
FLIGHT_LINE = re.compile(r'^\[mission\] flight:\s+([0-9.]+) /')


# -- measurements (plain /proc and /dev/shm reads) -----------------------------------------------
def proc_sample(pid: int) -> dict[str, float]:
    """RSS [MB], open fds and threads of a live process."""
    status = Path(f'/proc/{pid}/status').read_text()
    field = dict(line.split(':', 1) for line in status.splitlines() if ':' in line)
    return {'rss_mb': int(field['VmRSS'].split()[0]) / 1024.0, 'fds': len(os.listdir(f'/proc/{pid}/fd')),
            'threads': int(field['Threads'])}


def held_inodes() -> set[int]:
    """Inodes of files some process holds a lock on (/proc/locks: 'N: FLOCK ADVISORY WRITE pid maj:min:inode')."""
    inodes = set()
    for line in Path('/proc/locks').read_text().splitlines():
        parts = line.split()
        if len(parts) > 5 and parts[5].count(':') == 2:
            inodes.add(int(parts[5].rsplit(':', 1)[1]))
    return inodes


def shm_group(name: str) -> str:
    """The segment a /dev/shm file belongs to: fastdds_X, fastdds_X_el (its lock) and sem.fastdds_X_mutex."""
    base = name[4:] if name.startswith('sem.') else name
    for suffix in ('_el', '_mutex', '_sl'):
        if base.endswith(suffix):
            base = base[:-len(suffix)]
    return base


def shm_entries() -> set[str]:
    return {n for n in os.listdir('/dev/shm') if n.startswith(SHM_PREFIXES)}


def unheld_segments(names: set[str]) -> list[str]:
    """The Fast DDS segments among ``names`` (still in /dev/shm) whose lock files no process holds:
    a live participant holds its segment's `_el` lock, a dead one's segment is left behind."""
    held = held_inodes()
    groups: dict[str, bool] = {}
    for n in names:
        try:
            ino = os.stat(f'/dev/shm/{n}').st_ino
        except FileNotFoundError:
            continue
        g = shm_group(n)
        groups[g] = groups.get(g, False) or (n.endswith('_el') and ino in held)
    return sorted(g for g, alive in groups.items() if not alive)


def shm_port_domain(group: str) -> Optional[int]:
    """ROS domain of a Fast DDS port segment (fastdds_portN, N = 7400 + 250 domain + offset), else None."""
    m = re.fullmatch(r'fast(?:dds|rtps)_port(\d+)', group)
    return (int(m.group(1)) - 7400) // 250 if m and int(m.group(1)) >= 7400 else None


def domain_held(domain: int) -> bool:
    """Whether a process holds the project's reservation of ``domain`` (isac_bringup.domains)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    try:
        s.bind(('127.0.0.1', reservation_port(domain)))
        return False
    except OSError:
        return True
    finally:
        s.close()


def pids_mentioning(text: str) -> list[int]:
    """Live processes (other than this one) with ``text`` on their command line."""
    found = []
    for d in os.listdir('/proc'):
        if d.isdigit() and int(d) != os.getpid():
            try:
                if text in Path(f'/proc/{d}/cmdline').read_bytes().replace(b'\0', b' ').decode(errors='replace'):
                    found.append(int(d))
            except OSError:
                continue
    return found


def slope(xs: list[float], ys: list[float]) -> float:
    """Least-squares slope of ys over xs (0 with fewer than two points)."""
    n = len(xs)
    if n < 2:
        return 0.0
    mx, my = sum(xs) / n, sum(ys) / n
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx else 0.0


def check_bag(bag: Path) -> dict[str, Any]:
    """Decode every message of every topic with rosbags (the bag's own definitions) and again with
    mcap + mcap_ros2; both must read the same number of messages per topic."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    try:
        counts: dict[str, int] = {}
        with AnyReader([bag]) as reader:
            for conn, _t, raw in reader.messages():
                reader.deserialize(raw, conn.msgtype)
                counts[conn.topic] = counts.get(conn.topic, 0) + 1
        mcap_counts: dict[str, int] = {}
        for f in sorted(bag.glob('*.mcap')):
            with open(f, 'rb') as fh:
                for _schema, channel, _message, _decoded in make_reader(
                        fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
                    mcap_counts[channel.topic] = mcap_counts.get(channel.topic, 0) + 1
        if mcap_counts != counts:
            return {'readable': False, 'messages': sum(counts.values()),
                    'error': f'rosbags and mcap disagree: {counts} vs {mcap_counts}'}
        return {'readable': bool(counts), 'messages': sum(counts.values()), 'topics': len(counts),
                'error': '' if counts else 'no messages'}
    except Exception as exc:   # any failure to read is the finding
        return {'readable': False, 'messages': 0, 'error': f'{type(exc).__name__}: {exc}'.splitlines()[0]}


# -- long-lived processes ----------------------------------------------------------------------
class BeamformerClient:
    """A client node (own rclpy context in the beamformer's domain) calling /isac_beamformer/solve
    one request at a time, ``interval`` s apart, for as long as the soak runs."""

    def __init__(self, domain: int, interval: float) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from isac_common import topics
        from isac_msgs.srv import SolveBeamforming
        self.rclpy, self.interval, self.request_type = rclpy, interval, SolveBeamforming.Request
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain, signal_handler_options=rclpy.SignalHandlerOptions.NO)
        self.node = rclpy.create_node('soak_client', context=self.context)
        self.client = self.node.create_client(SolveBeamforming, topics.SOLVE_BEAMFORMING)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.stats = {'sent': 0, 'solved': 0, 'refused': 0, 'last_error': ''}
        self.stop = threading.Event()
        self.spinner = threading.Thread(target=self._spin, daemon=True)
        self.spinner.start()

    def _spin(self) -> None:
        while not self.stop.is_set() and self.context.ok():
            self.executor.spin_once(timeout_sec=0.1)

    def serve(self) -> None:
        from geometry_msgs.msg import Point
        k = 0
        while not self.stop.is_set():
            if not self.client.wait_for_service(timeout_sec=1.0):
                continue
            done = threading.Event()
            future = self.client.call_async(self.request_type(positions=[Point(x=100.0 + 10.0 * (k % 50), y=525.0, z=100.0)]))
            future.add_done_callback(lambda _f: done.set())
            self.stats['sent'] += 1
            while not done.wait(0.5) and not self.stop.is_set():
                pass
            if done.is_set():
                resp = future.result()
                self.stats['solved' if resp.success else 'refused'] += 1
                if not resp.success:
                    self.stats['last_error'] = resp.message
            k += 1
            self.stop.wait(self.interval)

    def participants(self) -> int:
        """Nodes the beamformer's domain lists (this client and the beamformer when nothing leaks)."""
        return len(self.node.get_node_names_and_namespaces())

    def close(self) -> None:
        self.stop.set()
        self.spinner.join(5.0)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


def dask_task(k: int) -> float:
    """A small cell of project work on the Dask worker: one slot of the quick scenario, 3 SCA steps."""
    import numpy as np
    from isac_beamformer.slot_solver import SolverOptions, solve_slot
    from isac_common.scenario import load_scenario
    res = solve_slot(load_scenario('quick'), np.array([100.0 + 10.0 * (k % 50), 525.0]),
                     options=SolverOptions(max_iterations=3, record_history=False))
    if res.status != 'optimal':
        raise RuntimeError(f'slot solve at x = {100.0 + 10.0 * (k % 50)}: {res.status}')
    return float(res.weighted_sum_rate)


def dask_serve(client: Any, stats: dict, stop: threading.Event, interval: float) -> None:
    k = 0
    while not stop.is_set():
        try:
            client.submit(dask_task, k, pure=False).result(timeout=600)
            stats['done'] += 1
        except Exception as exc:
            stats['failed'] += 1
            stats['last_error'] = f'{type(exc).__name__}: {exc}'.splitlines()[0]
        k += 1
        stop.wait(interval)


# -- missions ------------------------------------------------------------------------------------
def run_mission(index: int, kind: str, options: list[str], action: Optional[str], base: Path,
                params: Path, timeout: float, kill: str = 'alternate') -> dict[str, Any]:
    """One `isac mission` (quick scenario, --domain auto, own TMPDIR), with its mid-flight action;
    returns what happened and the leftovers right after it exited."""
    out = base / f'{index:03d}-{kind}'
    tmp = base / 'tmp' / f'{index:03d}'
    tmp.mkdir(parents=True)
    shm_before = shm_entries()
    slow = action is not None   # real time, so that the flight lasts long enough to act in it
    mission_params = params.with_name('slow.yaml') if slow else params
    cmd = [ISAC, 'mission', '--scenario', 'quick', '--params', str(mission_params), '--out', str(out),
           '--domain', 'auto', '--no-analysis', '--timeout', str(timeout), *options]
    log = base / f'{index:03d}-{kind}.log'
    t0 = time.monotonic()
    target = None
    if action == 'kill':
        target = KILL_TARGETS[(index // len(CYCLE)) % len(KILL_TARGETS)] if kill == 'alternate' else kill
    acted = ''
    with open(log, 'w') as fh:
        proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=dict(os.environ, TMPDIR=str(tmp)))
        while proc.poll() is None and action and not acted:
            if time.monotonic() - t0 > timeout:
                break
            flown = [float(m.group(1)) for m in map(FLIGHT_LINE.match, log.read_text().splitlines()) if m]
            if flown and flown[-1] >= 2.0:
                if action == 'sigint':
                    proc.send_signal(signal.SIGINT)
                    acted = f'SIGINT at sim t {flown[-1]:.1f} s'
                else:
                    pids = pids_mentioning(f'{EXECUTABLE[target]} --ros-args -r __node:={target} '
                                           f'--params-file {out / "params.yaml"}')
                    if pids:
                        os.kill(pids[0], signal.SIGKILL)
                        acted = f'SIGKILL {target} (pid {pids[0]}) at sim t {flown[-1]:.1f} s'
            time.sleep(0.5)
        try:
            code = proc.wait(timeout + 120)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
    wall = time.monotonic() - t0
    text = log.read_text(errors='replace')
    m = re.search(r'^\[mission\] ROS domain (\d+) ', text, re.M)
    domain = int(m.group(1)) if m else None
    # the leftovers first, right after the exit (the bag check takes seconds)
    left_shm = unheld_segments(shm_entries() - shm_before)
    left = {'left_shm': len(left_shm), 'left_shm_in_domain': sum(shm_port_domain(g) == domain for g in left_shm),
            'left_shm_names': left_shm[:20], 'left_domain_reservation': bool(domain is not None and domain_held(domain)),
            'left_tmp': len(os.listdir(tmp)), 'orphans': len(pids_mentioning(str(out)))}
    failed = (out / 'FAILED').read_text().strip() if (out / 'FAILED').exists() else ''
    expected = next(c[3] for c in CYCLE if c[0] == kind)
    why = ''
    if code not in expected:
        why = f'exit {code}, expected {expected}'
    elif action == 'kill' and f'process {target} died' not in failed:
        why = f'FAILED does not name the killed {target}: {failed!r}'
    elif action == 'sigint' and 'interrupted by SIGINT' not in failed:
        why = f'FAILED does not say the SIGINT: {failed!r}'
    elif action and not acted:
        why = 'the flight ended before the mid-flight action'
    return {'index': index, 'kind': kind, 'exit_code': code, 'as_expected': not why, 'why': why, 'action': acted,
            'wall_s': round(wall, 1), 'domain': domain, 'failed': failed.splitlines()[0] if failed else '',
            **left, **{f'bag_{k}': v for k, v in check_bag(out / 'bag').items()}}


def sample(boundary: int, procs: dict[str, int], client: BeamformerClient, bf_domain: int) -> dict[str, Any]:
    row: dict[str, Any] = {'boundary': boundary, 'time': round(time.time(), 1)}
    for name, pid in procs.items():
        for k, v in proc_sample(pid).items():
            row[f'{name}_{k}'] = round(v, 3) if isinstance(v, float) else v
    row['bf_domain_nodes'] = client.participants()
    row['bf_domain_shm_ports'] = sum(shm_port_domain(shm_group(n)) == bf_domain for n in shm_entries()
                                     if not n.endswith(('_el', '_mutex')))
    row['held_reservations'] = sum(domain_held(d) for d in range(MAX_DOMAIN_ID + 1))   # machine-wide, all users
    return row


def summarise(rows: list[dict], missions: list[dict], warmup: int) -> tuple[list[str], bool]:
    lines, ok = [], True
    fit = [r for r in rows if r['boundary'] >= warmup]
    xs = [r['boundary'] for r in fit]
    lines.append(f'{len(missions)} missions, samples at boundaries {warmup}..{rows[-1]["boundary"]} fitted '
                 f'(warm-up {warmup})')
    for name in ('beamformer', 'dask_worker', 'soak'):
        judged = name != 'soak'   # this process keeps every sample: reported, not judged
        parts = []
        for k, limit, unit in (('rss_mb', RSS_MB_PER_MISSION, 'MB'), ('fds', 0, ''), ('threads', 0, '')):
            ys = [r[f'{name}_{k}'] for r in fit]
            s = slope(xs, ys)
            bad = judged and len(xs) >= 2 and s > limit + 1e-9
            ok &= not bad
            parts.append(f'{k} {ys[0] if ys else "-"}->{ys[-1] if ys else "-"} slope {s:+.3f}{unit}/mission'
                         f'{" FAIL" if bad else ""}')
        lines.append(f'  {name:<12} ' + '; '.join(parts) + ('' if judged else ' (not judged)'))
    for k in ('bf_domain_nodes', 'bf_domain_shm_ports'):
        ys = [r[k] for r in fit]
        lines.append(f'  {k:<20} {min(ys)}..{max(ys)} slope {slope(xs, ys):+.3f}/mission')
    for m in missions:
        if not m['bag_readable'] or not m['as_expected']:
            ok = False
        lines.append(f"  #{m['index']:03d} {m['kind']:<7} exit {m['exit_code']} {m['wall_s']:6.1f} s "
                     f"bag {'ok' if m['bag_readable'] else 'UNREADABLE ' + m['bag_error']} ({m['bag_messages']} msgs) "
                     f"left: shm {m['left_shm']} (domain {m['left_shm_in_domain']}) reservation "
                     f"{int(m['left_domain_reservation'])} tmp {m['left_tmp']} orphans {m['orphans']}"
                     f"{'' if m['as_expected'] else ' UNEXPECTED: ' + m['why']}{' ' + m['action'] if m['action'] else ''}")
    for k in ('left_shm', 'left_domain_reservation', 'left_tmp', 'orphans'):
        lines.append(f'  leftovers {k}: {sum(int(m[k]) for m in missions)} over {len(missions)} missions')
    return lines, ok


def parse_args(argv: list[str]) -> Any:
    ap = ArgumentParser(prog='soak', description=__doc__.split('\n\n')[0])
    ap.add_argument('--minutes', type=float, default=60.0, help='start missions for this long [min]')
    ap.add_argument('--out', required=True, help='output directory (new or empty)')
    ap.add_argument('--warmup', type=int, default=len(CYCLE),
                    help='mission boundaries left out of the slopes (one-off allocations of the first cycle)')
    ap.add_argument('--request-interval', type=float, default=2.0, help='pause between beamformer requests [s]')
    ap.add_argument('--task-interval', type=float, default=2.0, help='pause between Dask tasks [s]')
    ap.add_argument('--kill', choices=('alternate', *KILL_TARGETS), default='alternate',
                    help='the node SIGKILLed in the killed mission (alternate: the plant, then the beamformer, ...)')
    ap.add_argument('--mission-timeout', type=float, default=900.0, help='--timeout of each mission [s]')
    a = ap.parse_args(argv)
    for name in ('minutes', 'request_interval', 'task_interval', 'mission_timeout'):
        v = getattr(a, name)
        if not (v == v and abs(v) != float('inf')) or v < 0 or (v == 0 and name in ('minutes', 'mission_timeout')):
            ap.error(f'--{name.replace("_", "-")} must be a finite number {"> 0" if name in ("minutes", "mission_timeout") else ">= 0"}, not {v:g}')
    if a.warmup < 0:
        ap.error(f'--warmup must be >= 0, not {a.warmup}')
    if output_dir_error(a.out) or (Path(a.out).is_dir() and any(Path(a.out).iterdir())):
        ap.error(output_dir_error(a.out) or f'--out {a.out} is not empty; choose another')
    return a


def main(argv: Optional[list[str]] = None) -> int:
    a = parse_args(sys.argv[1:] if argv is None else argv)
    base = Path(a.out).resolve()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')   # as the tests and cells: no LAN traffic
    (base / 'missions').mkdir(parents=True, exist_ok=True)
    params = base / 'cheap.yaml'
    params.write_text(yaml.safe_dump(CHEAP_PARAMS))
    slow = {n: {'ros__parameters': dict(v['ros__parameters'])} for n, v in CHEAP_PARAMS.items()}
    slow['plant']['ros__parameters']['real_time_factor'] = 1.0
    (base / 'slow.yaml').write_text(yaml.safe_dump(slow))

    bf_domain, bf_hold = reserve_domain(range(1, MAX_DOMAIN_ID + 1))
    bf_log = open(base / 'beamformer.log', 'w')
    beamformer = subprocess.Popen([ISAC, 'run', 'isac_beamformer', 'beamformer', '--ros-args', '-r',
                                   '__node:=isac_beamformer', '-p', 'scenario:=quick', '-p', 'workers:=1',
                                   '-p', 'max_sca_iterations:=10'], stdout=bf_log, stderr=subprocess.STDOUT,
                                  env=dict(os.environ, ROS_DOMAIN_ID=str(bf_domain)))
    from distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None)
    dask = Client(cluster)
    worker_pid = next(iter(dask.run(os.getpid).values()))
    client = BeamformerClient(bf_domain, a.request_interval)
    stop = threading.Event()
    dask_stats = {'done': 0, 'failed': 0, 'last_error': ''}
    threads = [threading.Thread(target=client.serve, daemon=True),
               threading.Thread(target=dask_serve, args=(dask, dask_stats, stop, a.task_interval), daemon=True)]
    for t in threads:
        t.start()
    procs = {'beamformer': beamformer.pid, 'dask_worker': worker_pid, 'soak': os.getpid()}
    rows: list[dict] = []
    missions: list[dict] = []
    print(f'soak: beamformer pid {beamformer.pid} in ROS domain {bf_domain}, Dask worker pid {worker_pid}; '
          f'missions for {a.minutes:g} min into {base}', flush=True)
    try:
        while client.stats['solved'] + client.stats['refused'] < 1 or dask_stats['done'] + dask_stats['failed'] < 1:
            if beamformer.poll() is not None:
                raise RuntimeError(f'the beamformer exited ({beamformer.returncode}): see {base / "beamformer.log"}')
            time.sleep(0.5)   # both long-lived processes have served once before the baseline
        rows.append({**sample(0, procs, client, bf_domain), 'bf_solved': client.stats['solved'], 'dask_done': dask_stats['done']})
        end = time.monotonic() + 60.0 * a.minutes
        index = 0
        while time.monotonic() < end:
            kind, options, action, _ = CYCLE[index % len(CYCLE)]
            m = run_mission(index, kind, options, action, base / 'missions', params, a.mission_timeout, a.kill)
            missions.append(m)
            if beamformer.poll() is not None:
                raise RuntimeError(f'the beamformer exited ({beamformer.returncode}) during mission {index}')
            rows.append({**sample(index + 1, procs, client, bf_domain), 'bf_solved': client.stats['solved'],
                         'dask_done': dask_stats['done']})
            print(f'soak: mission {index} {kind}: exit {m["exit_code"]}, {m["wall_s"]} s, bag '
                  f'{"ok" if m["bag_readable"] else "UNREADABLE"}; {json.dumps(rows[-1])}', flush=True)
            index += 1
    finally:
        stop.set()
        client.close()
        dask.close()
        cluster.close()
        beamformer.send_signal(signal.SIGINT)
        try:
            beamformer.wait(30)
        except subprocess.TimeoutExpired:
            beamformer.kill()
        bf_log.close()
        bf_hold.close()
        (base / 'samples.json').write_text(json.dumps({'samples': rows, 'missions': missions,
                                                       'beamformer_client': client.stats, 'dask': dask_stats},
                                                      indent=1))
        if rows:
            with open(base / 'samples.csv', 'w', newline='') as fh:
                w = csv.DictWriter(fh, fieldnames=list(rows[-1]))
                w.writeheader()
                w.writerows(rows)
    lines, ok = summarise(rows, missions, min(a.warmup, max(len(rows) - 2, 0)))
    lines.append(f'  beamformer requests: {client.stats["sent"]} sent, {client.stats["solved"]} solved, '
                 f'{client.stats["refused"]} refused {client.stats["last_error"]!r}; Dask tasks: '
                 f'{dask_stats["done"]} done, {dask_stats["failed"]} failed {dask_stats["last_error"]!r}')
    ok &= client.stats['refused'] == 0 and dask_stats['failed'] == 0 and bool(missions)
    lines.append(f'soak: {"PASS" if ok else "FAIL"} (RSS <= {RSS_MB_PER_MISSION} MB, fds and threads <= 0 per '
                 'mission; every bag readable; every mission as expected; every request answered)')
    (base / 'summary.txt').write_text('\n'.join(lines) + '\n')
    print('\n'.join(lines), flush=True)
    return 0 if ok else 1


if __name__ == '__main__':
    sys.exit(main())
