"""One cell of a sweep or study: a whole `isac mission` described by plain data, run on a Dask
worker in the worker's own ROS domain, its output directory shipped back as bytes.

Worker side only (no client logic here): ``run_cell`` is the Dask task, ``RosDomainPlugin``
reserves one ROS domain per worker process (``isac_bringup.domains``; the domain id is held by
a bound localhost port, so workers of one host never share a domain, and a mission process
inherits the socket so the id stays taken until its graph is down). A worker runs one cell at
a time (start workers with ``--nthreads 1``; more threads only queue behind the lock).

A cell's configuration (``CellConfig.to_key_dict``) holds everything that determines its
result: scheme, the resolved scenario, threshold, beam mode, the params override, the
disturbance profile's values, the seed and the source commit; its hash is the cell's key.
The worker refuses a cell built at another commit than its own source tree.

A worker that dies mid-cell (SIGKILL, OOM, a lost node) takes its mission's process tree with
it (``isac_bringup.lifeline``: the mission watches its parent and stops its graph, the nodes
die with the mission); Dask re-runs the cell on another worker. A mission still running
``MISSION_DEADLINE_GRACE_S`` after its own ``--timeout`` is stopped by the worker.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import socket
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Optional

import yaml
from distributed import WorkerPlugin, get_worker

from isac_bringup.domains import reserve_domain
from isac_bringup.lifeline import PARENT_PID_ENV
from isac_common.cliargs import FLIGHT_VIOLATIONS
from isac_analysis.provenance import REPO_ROOT, source_commit, tree_dirty  # noqa: F401 (one home: provenance)

DOMAIN_IDS = range(102, 232)     # graph tests use 1..101
CELL_EVENT_TOPIC = 'isac-cell'   # worker -> client: a cell started (progress)
# a mission past its own --timeout by this much is stopped by the worker [s]; SIGTERM to SIGKILL [s]
MISSION_DEADLINE_GRACE_S = 180.0
MISSION_STOP_GRACE_S = 120.0


FLOWN = ('ok', 'violations')   # statuses of a cell whose mission flew to the end (metrics.json written)


def flown_status(metrics_file: Path) -> tuple[str, str]:
    """(status, message) of a flown cell from its metrics.json verdict: ok, or violations with
    the verdict line (each missed bound, measured vs allowed)."""
    from isac_analysis.verdict import describe
    verdict = json.loads(Path(metrics_file).read_text()).get('verdict')
    if verdict is None or verdict['held']:
        return 'ok', ''
    return 'violations', describe(verdict)


@dataclass(frozen=True)
class CellConfig:
    """Everything a mission cell depends on, as plain JSON-able data."""

    name: str                              # directory under OUT/cells (not part of the key)
    scheme: str
    scenario: dict                         # the resolved scenario (Scenario.to_dict())
    theta_th_dbm: Optional[float]
    beam_mode: Optional[str]
    params: Optional[dict]                 # ROS params override (merged by `isac mission`)
    disturbance: Optional[dict]            # DisturbanceProfile.to_dict() or None (plant defaults)
    seed: int
    commit: str
    fly_infeasible: bool = False           # `isac mission --fly-infeasible`
    world: Optional[str] = None            # `isac mission --world` (None: the params file's, static)
    online: bool = False                   # `isac mission --online` (receding replanning, real time)
    oracle: bool = False                   # `isac mission --oracle`: the plan knows the world's true tracks
    tasks: Optional[list] = None           # `isac mission --tasks`: sensing tasks requested in flight
    timeout_s: float = 3600.0              # not part of the key
    plan_cache: Optional[str] = None       # `isac mission --plan-cache` (not part of the key: the same plan)
    labels: dict = field(default_factory=dict)   # table columns (not part of the key)

    def to_key_dict(self) -> dict:
        d = asdict(self)
        for k in ('name', 'timeout_s', 'labels', 'plan_cache'):
            d.pop(k)
        for k, default in (('world', None), ('online', False), ('oracle', False), ('tasks', None)):
            if d[k] == default:   # the key of a cell from before these options is unchanged
                d.pop(k)
        return d

    @property
    def key(self) -> str:
        blob = json.dumps(self.to_key_dict(), sort_keys=True, separators=(',', ':'), allow_nan=True)
        return hashlib.sha256(blob.encode()).hexdigest()

    def mission_args(self, workdir: Path) -> list[str]:
        """`isac mission` options for this cell; input files are written into ``workdir``
        (the worker may be another host: nothing is read from the client's file system)."""
        scn = workdir / 'scenario_in.yaml'
        scn.write_text(yaml.safe_dump(self.scenario, sort_keys=False))
        # a cell's metrics and figure data, no figure drawn (drawing is ~70 % of its analysis' CPU;
        # the study reads the CSVs; `isac figures CELL` draws a cell's figures when wanted; the
        # sweep's and study's own figures are written in every format)
        args = ['--scheme', self.scheme, '--scenario', str(scn), '--seed', str(self.seed),
                '--timeout', str(self.timeout_s), '--no-figures']
        if self.theta_th_dbm is not None:
            args += ['--theta-th-dbm', repr(float(self.theta_th_dbm))]
        if self.beam_mode:
            args += ['--beam-mode', self.beam_mode]
        if self.fly_infeasible:
            args += ['--fly-infeasible']
        if self.world is not None:
            args += ['--world', self.world]
        if self.online:
            args += ['--online']
        if self.oracle:
            args += ['--oracle']
        if self.plan_cache:
            args += ['--plan-cache', self.plan_cache]
        if self.tasks is not None:
            p = workdir / 'tasks_in.yaml'
            p.write_text(yaml.safe_dump({'tasks': self.tasks}, sort_keys=False))
            args += ['--tasks', str(p)]
        if self.params:
            p = workdir / 'params_in.yaml'
            p.write_text(yaml.safe_dump(self.params, sort_keys=False))
            args += ['--params', str(p)]
        if self.disturbance is not None:
            p = workdir / 'disturbance_in.yaml'
            p.write_text(yaml.safe_dump(self.disturbance, sort_keys=False))
            args += ['--disturbance', str(p)]
        return args


# -- worker side ---------------------------------------------------------------------------
_domain_lock = threading.Lock()     # one cell at a time per worker process (one domain)
_domain: Optional[tuple[int, socket.socket]] = None


def worker_domain() -> int:
    """This process's ROS domain id, reserved on first use and held until the process exits."""
    global _domain
    if _domain is None:
        _domain = reserve_domain(DOMAIN_IDS)
    return _domain[0]


class RosDomainPlugin(WorkerPlugin):
    """Reserves the worker process's ROS domain when it joins (also when it joins later or is
    restarted by its nanny), so that the client can print them."""

    idempotent = True

    def setup(self, worker: Any) -> None:
        worker_domain()

    def teardown(self, worker: Any) -> None:
        global _domain
        if _domain is not None:
            _domain[1].close()
            _domain = None


def _stop_mission(proc: subprocess.Popen, grace_s: float = MISSION_STOP_GRACE_S) -> None:
    """SIGTERM (the mission stops its graph in order and closes the bag), SIGKILL after
    ``grace_s`` (its nodes then get SIGKILL from the kernel: ``lifeline``)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _clean_stale_workdirs(base: Path) -> None:
    """Remove work directories left by worker processes that died mid-cell."""
    for d in base.glob('isac-cell-*'):
        try:
            pid = int(d.name.split('-')[2])
        except (IndexError, ValueError):
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except PermissionError:
            pass


def pack(directory: Path) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode='w:gz', compresslevel=1) as tar:
        for p in sorted(directory.iterdir()):
            tar.add(p, arcname=p.name)
    return buf.getvalue()


def unpack(archive: bytes, directory: Path) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    with tarfile.open(fileobj=io.BytesIO(archive), mode='r:gz') as tar:
        tar.extractall(directory, filter='data')


def _event(kind: str, **data: Any) -> None:
    try:
        get_worker().log_event(CELL_EVENT_TOPIC, {'kind': kind, **data})
    except ValueError:   # not on a Dask worker (called directly)
        pass


def _worker_address() -> str:
    try:
        return get_worker().address
    except ValueError:
        return f'local:{os.getpid()}'


def environment_probe() -> dict[str, str]:
    """Where this process imports the project from and at which commit: run once on the
    scheduler and on every worker before a study submits its cells (cluster.cluster_problem).
    Unpickling this function imports isac_tools (and, in its body, isac_bringup), so a process that cannot import the project
    fails right there, with the missing module named."""
    import isac_bringup
    return {'package': str(Path(isac_bringup.__file__).resolve().parent), 'commit': source_commit(),
            'host': socket.gethostname()}


def run_cell(config: CellConfig) -> dict[str, Any]:
    """The Dask task: run the cell's mission in this worker's ROS domain; return its status,
    timings and its whole output directory (metrics.json, FAILED, logs, bag, figures) packed."""
    worker = _worker_address()
    host = socket.gethostname()
    base = {'name': config.name, 'key': config.key, 'worker': worker, 'host': host, 'pid': os.getpid()}
    commit = source_commit()
    if commit != config.commit:
        return {**base, 'status': 'failed', 'exit_code': None, 'domain': None, 'mission_wall_s': 0.0,
                'message': f'worker {worker} on {host} has source commit {commit[:12]}, the client '
                           f'{config.commit[:12]}: deploy the same commit on every worker',
                'archive': None}
    with _domain_lock:
        domain = worker_domain()
        sock = _domain[1]
        tmp_base = Path(os.environ.get('ISAC_CELL_TMPDIR') or tempfile.gettempdir())
        _clean_stale_workdirs(tmp_base)
        work = Path(tempfile.mkdtemp(prefix=f'isac-cell-{os.getpid()}-', dir=tmp_base))
        try:
            _event('start', name=config.name, key=config.key, worker=worker, host=host, pid=os.getpid(),
                   domain=domain, time=time.time())
            out = work / 'out'
            cmd = [sys.executable, '-m', 'isac_bringup.cli', 'mission', *config.mission_args(work),
                   '--out', str(out)]
            # ISAC_PARENT_PID: the mission stops its graph as soon as this worker is gone, however
            # it dies (isac_bringup.lifeline; its nodes die with it)
            env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST',
                       PYTHONUNBUFFERED='1', **{PARENT_PID_ENV: str(os.getpid())})
            t0 = time.monotonic()
            log = work / 'mission.log'
            overdue = None
            with open(log, 'w') as fh:
                proc = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=env,
                                        pass_fds=(sock.fileno(),))
                try:
                    code = proc.wait(config.timeout_s + MISSION_DEADLINE_GRACE_S)
                except subprocess.TimeoutExpired:   # the mission's own --timeout did not end it
                    overdue = (f'mission still running {config.timeout_s + MISSION_DEADLINE_GRACE_S:.0f} s '
                               f'after its start (--timeout {config.timeout_s:.0f} s): stopped by the worker')
                    _stop_mission(proc)
                    code = proc.returncode
                except BaseException:
                    _stop_mission(proc)
                    raise
            wall = time.monotonic() - t0
            out.mkdir(exist_ok=True)
            shutil.copy(log, out / 'mission.log')
            if code in (0, FLIGHT_VIOLATIONS) and (out / 'metrics.json').is_file():
                # flown to the end: held its bounds (ok), or not (violations, a result, not a failure)
                status, message = flown_status(out / 'metrics.json')
            else:
                status = 'failed'
                message = overdue or ''
                if not message and (out / 'FAILED').is_file():
                    lines = (out / 'FAILED').read_text().strip().splitlines()
                    message = lines[0] if lines else ''
                if not message:
                    lines = [ln for ln in log.read_text(errors='replace').splitlines() if ln.strip()]
                    message = lines[-1] if lines else f'exit {code}'
            return {**base, 'status': status, 'exit_code': code, 'message': message, 'domain': domain,
                    'mission_wall_s': wall, 'archive': pack(out)}
        finally:
            shutil.rmtree(work, ignore_errors=True)
