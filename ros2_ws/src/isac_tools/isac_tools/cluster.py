"""Client side of sweeps and studies: cells (``isac_tools.cells``) as Dask tasks.

- Cluster: an embedded ``LocalCluster`` (worker processes, one thread each, as many as the
  machine has cores unless ``--jobs`` says otherwise, scheduler and dashboard on 127.0.0.1),
  or any running Dask scheduler by address (``--scheduler tcp://HOST:PORT`` or
  ``DASK_SCHEDULER_ADDRESS``), whatever deployed it. Every worker reserves its own ROS
  domain (``cells.RosDomainPlugin``).
- Reuse: a cell whose directory ``OUT/cells/NAME`` holds ``metrics.json`` and a ``cell.json``
  with the same key (hash of the full configuration, commit and seed included) is not run
  again.
- Results: each task returns the mission's output directory as bytes; it is unpacked under
  ``OUT/cells/NAME`` (atomically: a partial directory is renamed into place), with
  ``cell.json`` (key, configuration, worker, domain, attempts, wall times) beside it.
- Flight verdicts: a mission that flew to the end but missed a bound of its flight verdict
  (exit 3) is a finished cell with status ``violations`` (reused like an ``ok`` one, never
  retried: the same configuration flies the same flight); rows carry ``verdict`` (held /
  violated) also when reused.
- Failures: a failed cell (mission failed, task raised, or Dask gave up after lost workers)
  is submitted once more, preferring the other workers; if that fails too it is reported
  (its FAILED and logs are kept under its directory, and the next run tries it again).
  A worker that dies mid-cell is Dask's business: the scheduler re-runs its task elsewhere.
- Progress: dashboard address at start; a line per started and finished cell with the
  counts done / running / failed / queued and the cell's wall time; every 30 s the running
  cells with their elapsed times.
"""
from __future__ import annotations

import json
import logging
import os
import queue
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Optional, Sequence

from isac_tools.cells import (CELL_EVENT_TOPIC, FLOWN, CellConfig, RosDomainPlugin, environment_probe, run_cell,
                                unpack, worker_domain)

CELL_FILE = 'cell.json'
THREAD_CAPS = ('OMP_NUM_THREADS', 'MKL_NUM_THREADS', 'OPENBLAS_NUM_THREADS')
HEARTBEAT_S = 30.0


def scheduler_address(arg: Optional[str]) -> Optional[str]:
    return arg or os.environ.get('DASK_SCHEDULER_ADDRESS') or None


def cached(config: CellConfig, cell_dir: Path) -> Optional[dict]:
    """The stored cell.json if this exact configuration finished in ``cell_dir``, else None."""
    meta, metrics = cell_dir / CELL_FILE, cell_dir / 'metrics.json'
    if not (meta.is_file() and metrics.is_file()):
        return None
    try:
        info = json.loads(meta.read_text())
    except (OSError, ValueError):
        return None
    return info if info.get('key') == config.key and info.get('status') in FLOWN else None


class CellRunner:
    """Runs cells on a Dask cluster and writes their results under ``out/cells``."""

    def __init__(self, prog: str, out: Path, scheduler: Optional[str] = None, jobs: Optional[int] = None,
                 say: Optional[Callable[[str], None]] = None) -> None:
        self.prog = prog
        self.out = Path(out)
        self.cells_dir = self.out / 'cells'
        self.scheduler = scheduler_address(scheduler)
        self.jobs = jobs
        self.say = say or (lambda text: print(f'[{prog}] {text}', flush=True))
        self.client: Any = None
        self.cluster: Any = None
        self.events: queue.Queue = queue.Queue()
        self.running: dict[str, dict] = {}    # name -> start event
        self.counts = {'done': 0, 'violations': 0, 'failed': 0, 'cached': 0}
        self.total = 0

    # -- cluster -------------------------------------------------------------------------------
    def connect(self, n_cells: int, commit: Optional[str] = None) -> None:
        from distributed import Client, LocalCluster
        if self.scheduler:
            self.client = Client(self.scheduler, timeout='60s')
            where = f'scheduler {self.scheduler}'
            problem = cluster_problem(self.client, commit or 'unknown', self.scheduler)
            if problem:
                self.close()
                raise InputError(problem)
        else:
            n = self.jobs or os.cpu_count() or 1
            n = max(1, min(n, n_cells))
            # processes: each worker its own process and ROS domain; one thread: one cell at a time
            # the embedded workers run this very tree: they take the client's commit (read once, at
            # start), so a commit made while the study runs does not make them refuse its cells
            env = {'ISAC_SOURCE_COMMIT': commit} if commit and commit != 'unknown' else {}
            # Dask's nannies cap the BLAS/OpenMP threads of their workers (pre-spawn-environ), for
            # tasks computing inside the worker; a cell's mission is processes of its own, and with
            # the caps it computed other last bits than `isac mission` run here (another summation
            # order): the embedded workers keep this process's thread settings
            import dask
            uncapped = {f'distributed.nanny.pre-spawn-environ.{k}': None for k in THREAD_CAPS}
            with dask.config.set(uncapped):
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host='127.0.0.1',
                                            dashboard_address='127.0.0.1:0', memory_limit=0,
                                            silence_logs=logging.ERROR, env=env)
            self.client = Client(self.cluster)
            where = f'embedded LocalCluster ({n} worker processes)'
        self.say(f'Dask: {where}; dashboard {self.client.dashboard_link}')
        self.client.subscribe_topic(CELL_EVENT_TOPIC, self.events.put)
        self.client.register_plugin(RosDomainPlugin(), name='isac-ros-domain')
        domains = self.client.run(worker_domain)
        if domains:
            self.say(f'{len(domains)} workers, ROS domains {sorted(domains.values())} '
                     f'({", ".join(f"{w}: {d}" for w, d in sorted(domains.items()))})')
        else:
            self.say('no workers yet: cells wait for the first worker to join')

    def close(self) -> None:
        if self.client is not None:
            try:
                self.client.close()
            except Exception:
                pass
        if self.cluster is not None:
            try:
                self.cluster.close()
            except Exception:
                pass
        self.client = self.cluster = None

    def workers(self) -> list[str]:
        return list(self.client.scheduler_info(n_workers=-1).get('workers', {}))

    # -- progress --------------------------------------------------------------------------------
    def _tally(self) -> str:
        queued = self.total - sum(self.counts.values()) - len(self.running)
        return (f'{self.counts["done"] + self.counts["violations"] + self.counts["cached"]}/{self.total} done '
                f'({self.counts["cached"]} reused, {self.counts["violations"]} with violations), '
                f'{len(self.running)} running, {self.counts["failed"]} failed, {max(queued, 0)} queued')

    def _drain_events(self) -> None:
        while True:
            try:
                ev = self.events.get_nowait()
            except queue.Empty:
                return
            msg = ev[1] if isinstance(ev, tuple) and len(ev) == 2 else ev
            if not isinstance(msg, dict) or msg.get('kind') != 'start':
                continue
            name = msg['name']
            prev = self.running.get(name)
            self.running[name] = dict(msg, t_client=time.monotonic())
            again = (f' (again: its previous worker {prev["worker"]} was lost)'
                     if prev is not None and prev.get('worker') != msg['worker'] else '')
            self.say(f'{name}: started on {msg["worker"]} (host {msg["host"]}, pid {msg["pid"]}, '
                     f'ROS domain {msg["domain"]}){again}; {self._tally()}')

    def _heartbeat(self) -> None:
        if self.running:
            now = time.monotonic()
            self.say('running: ' + ', '.join(f'{n} ({now - e["t_client"]:.0f} s on {e["worker"]})'
                                            for n, e in sorted(self.running.items())))

    # -- results -----------------------------------------------------------------------------------
    def _write(self, config: CellConfig, res: dict, attempts: int) -> Path:
        """Unpack a finished cell under out/cells/NAME (replacing any stale directory)."""
        cell_dir = self.cells_dir / config.name
        partial = self.cells_dir / f'.{config.name}.partial'
        shutil.rmtree(partial, ignore_errors=True)
        if res.get('archive'):
            unpack(res['archive'], partial)
        else:
            partial.mkdir(parents=True)
            (partial / 'FAILED').write_text(res.get('message', 'failed') + '\n')
        info = {'key': config.key, 'name': config.name, 'status': res['status'], 'message': res.get('message', ''),
                'attempts': attempts, 'worker': res.get('worker'), 'host': res.get('host'),
                'domain': res.get('domain'), 'mission_wall_s': res.get('mission_wall_s'),
                'client_wall_s': res.get('client_wall_s'), 'finished_at': time.strftime('%Y-%m-%dT%H:%M:%S%z'),
                'labels': config.labels, 'config': config.to_key_dict()}
        (partial / CELL_FILE).write_text(json.dumps(info, indent=2))
        if cell_dir.exists():
            shutil.rmtree(cell_dir)
        partial.rename(cell_dir)
        return cell_dir

    @staticmethod
    def _row(config: CellConfig, cell_dir: Path, info: dict, status: str) -> dict:
        metrics = None
        if (cell_dir / 'metrics.json').is_file():
            metrics = json.loads((cell_dir / 'metrics.json').read_text())
        wall = info.get('mission_wall_s')
        verdict = (metrics or {}).get('verdict')
        return {'name': config.name, 'key': config.key, 'status': status, 'dir': str(cell_dir),
                # the flight verdict, also of a reused cell: held, violated, or None (not flown)
                'verdict': None if verdict is None else ('held' if verdict['held'] else 'violated'),
                'wall_s': round(wall, 1) if status != 'cached' and wall is not None else 0.0,
                'attempts': info.get('attempts', 0) if status != 'cached' else 0,
                'worker': info.get('worker'), 'message': info.get('message', ''), 'metrics': metrics,
                'labels': config.labels}

    def run(self, configs: Sequence[CellConfig], on_row: Optional[Callable[[dict], None]] = None) -> list[dict]:
        """Every cell's row (in the order of ``configs``): status ok / cached / failed, metrics."""
        names = [c.name for c in configs]
        if len(set(names)) != len(names):
            raise ValueError('cell names must be unique')
        self.cells_dir.mkdir(parents=True, exist_ok=True)
        self.total = len(configs)
        rows: dict[str, dict] = {}
        todo = []
        for c in configs:
            info = cached(c, self.cells_dir / c.name)
            if info is not None:
                self.counts['cached'] += 1
                rows[c.name] = self._row(c, self.cells_dir / c.name, info, 'cached')
                if on_row:
                    on_row(rows[c.name])
            else:
                todo.append(c)
        if not todo:
            self.say(f'all {len(configs)} cells reused from {self.cells_dir}; no cluster needed')
            return [rows[n] for n in names]
        self.connect(len(todo), commit=todo[0].commit)
        try:
            self._run(todo, rows, on_row)
        finally:
            self.close()
        return [rows[n] for n in names]

    def _submit(self, config: CellConfig, attempt: int, workers: Optional[list[str]] = None) -> Any:
        return self.client.submit(run_cell, config, key=f'cell-{config.name}-{config.key[:10]}-{attempt}',
                                  pure=False, workers=workers or None, allow_other_workers=bool(workers))

    def _run(self, todo: list[CellConfig], rows: dict, on_row: Optional[Callable[[dict], None]]) -> None:
        from distributed import wait
        self.say(f'{len(todo)} cells to run, {self.counts["cached"]} reused')
        pending: dict[Any, tuple[CellConfig, int, float]] = {}
        for c in todo:
            pending[self._submit(c, 1)] = (c, 1, time.monotonic())
        last_beat = time.monotonic()
        while pending:
            try:
                done, _ = wait(list(pending), timeout=1.0, return_when='FIRST_COMPLETED')
            except TimeoutError:
                done = set()
            self._drain_events()
            if time.monotonic() - last_beat > HEARTBEAT_S:
                last_beat = time.monotonic()
                self._heartbeat()
            for fut in done:
                config, attempt, t_submit = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:   # the task raised, or Dask gave up on it (KilledWorker)
                    res = {'status': 'failed', 'message': f'{type(exc).__name__}: {exc}'.splitlines()[0],
                           'worker': None, 'archive': None}
                res['client_wall_s'] = time.monotonic() - t_submit
                self._drain_events()
                start = self.running.pop(config.name, None)
                if res['status'] not in FLOWN and attempt == 1:
                    failed_on = res.get('worker') or (start or {}).get('worker')
                    others = [w for w in self.workers() if w != failed_on]
                    self.say(f'{config.name}: failed on {failed_on} ({res.get("message")}); retrying once'
                             + (f' on another worker' if others else ' (no other worker: same one)'))
                    pending[self._submit(config, 2, others)] = (config, 2, time.monotonic())
                    continue
                cell_dir = self._write(config, res, attempt)
                status = res['status'] if res['status'] in FLOWN else 'failed'
                self.counts[{'ok': 'done'}.get(status, status)] += 1
                row = self._row(config, cell_dir, json.loads((cell_dir / CELL_FILE).read_text()), status)
                rows[config.name] = row
                wall = res.get('mission_wall_s')
                self.say(f'{config.name}: {status}' + (f' ({res.get("message")})' if status != 'ok' else '')
                         + (f' in {wall:.1f} s' if wall else '') + f' on {res.get("worker")}'
                         + (f' (attempt {attempt})' if attempt > 1 else '') + f'; {self._tally()}')
                if on_row:
                    on_row(row)


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f'{type(exc).__name__}: {text[-1] if text else ""}'.rstrip(': ')


def cluster_problem(client: Any, commit: str, address: str) -> str:
    """Why the scheduler at ``address`` or one of its workers cannot run this project's cells at
    ``commit`` (it cannot import the project, or has another commit), or ''.  Checked once,
    before any cell is submitted (a scheduler started outside the workspace otherwise fails every
    cell with "Error during deserialization of the task graph")."""
    def other(found: str) -> bool:
        return commit != 'unknown' and found != commit
    try:
        info = client.run_on_scheduler(environment_probe)
    except Exception as exc:
        return (f'the Dask scheduler {address} cannot import the project ({_first_line(exc)}); start it '
                'inside the workspace: ./isac exec dask scheduler')
    if other(info['commit']):
        return (f'the Dask scheduler {address} runs the project at commit {info["commit"][:12]} '
                f'({info["package"]}), the client at {commit[:12]}: restart it from the same commit')
    bad = []
    for worker, res in sorted(client.run(environment_probe, on_error='return').items()):
        if isinstance(res, BaseException):
            bad.append(f'{worker} cannot import the project ({_first_line(res)})')
        elif other(res['commit']):
            bad.append(f'{worker} runs commit {res["commit"][:12]} ({res["package"]})')
    if bad:
        return (f'Dask workers of {address}: {"; ".join(bad)}; the client is at commit {commit[:12]}: start '
                'every worker inside the workspace at that commit (./isac exec dask worker ADDR)')
    return ''


# -- what sweep and study share: options and inputs -------------------------------------------------
def add_cluster_args(ap: Any) -> None:
    ap.add_argument('--scheduler', default=None, metavar='tcp://HOST:PORT',
                    help='run the cells on this Dask scheduler (default: $DASK_SCHEDULER_ADDRESS, '
                         'else an embedded LocalCluster)')
    ap.add_argument('--jobs', type=int, default=None,
                    help='worker processes of the embedded cluster (default: one per core)')
    ap.add_argument('--timeout', type=float, default=3600.0, help='wall-time limit of one mission [s]')
    ap.add_argument('--fly-infeasible', action='store_true',
                    help='fly plans that fail the planner\'s acceptance test (isac mission --fly-infeasible); '
                         'without it such a cell fails')


class InputError(Exception):
    """Bad input of a sweep or study (one line)."""


def load_inputs(args: Any) -> tuple[dict, Optional[dict]]:
    """The resolved scenario (as a dict) and the params override of ``args``; InputError if bad."""
    from isac_common.errors import InputError as FileInputError
    from isac_common.files import read_mapping
    from isac_common.scenario import ScenarioError, load_scenario
    import math
    from isac_common.cliargs import output_dir_error
    from uav_dynamics_sim.disturbances import MAX_SEED
    if args.jobs is not None and args.jobs < 1:
        raise InputError('--jobs must be >= 1')
    if not (math.isfinite(args.timeout) and args.timeout > 0):
        raise InputError('--timeout must be a finite number of seconds > 0')
    if getattr(args, 'seed', None) is not None and not 0 <= args.seed <= MAX_SEED:
        raise InputError(f'--seed must be in 0..{MAX_SEED}, not {args.seed}')
    if output_dir_error(args.out):
        raise InputError(output_dir_error(args.out))
    try:
        scenario = load_scenario(args.scenario).to_dict()
    except (ScenarioError, FileInputError, OSError) as exc:
        raise InputError(str(exc)) from None
    params = None
    if args.params:
        try:
            params = read_mapping(args.params, what='params file', allow_empty=True) or None
        except FileInputError as exc:
            raise InputError(str(exc)) from None
    return scenario, params


def client_commit(say: Callable[[str], None]) -> str:
    """The client's source commit (part of every cell key), with a warning for edits not in it."""
    from isac_tools.cells import source_commit, tree_dirty
    commit = source_commit()
    if commit == 'unknown':
        say('warning: source commit unknown (no git, no ISAC_SOURCE_COMMIT): cells are keyed without it')
    elif tree_dirty():
        say(f'warning: uncommitted changes in the source tree are not part of the cell keys '
            f'(commit {commit[:12]})')
    return commit


def write_csv(path: Path, rows: list[dict], fields: Sequence[str]) -> None:
    """The result table of a sweep or study as CSV (columns ``fields``, extra keys ignored)."""
    import csv
    with open(path, 'w', newline='') as fh:
        w = csv.DictWriter(fh, fieldnames=list(fields), extrasaction='ignore')
        w.writeheader()
        w.writerows(rows)


def report_written(say: Callable[[str], None], written: Sequence[Path], rows: list[dict]) -> int:
    """Say what was written and how many cells held their flight bounds, missed them (flown,
    reported apart) or failed; the exit code (1 if any cell failed; a violation is a result)."""
    failed = sum(r['status'] == 'failed' for r in rows)
    violated = sum(r.get('verdict') == 'violated' for r in rows)
    say(f'wrote {", ".join(str(p) for p in written)}; of {len(rows)} cells {len(rows) - failed - violated} ok, '
        f'{violated} completed with violations, {failed} failed')
    return 1 if failed else 0
