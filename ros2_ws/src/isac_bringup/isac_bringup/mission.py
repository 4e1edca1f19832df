"""`isac mission`: plan, fly and record one mission as real ROS 2 processes (the launch
replacement), then analyse the bag.

Processes (own names, own logs in OUT/logs/): recorder, isac_beamformer, sensing_monitor, visualizer,
isac_world, plant, planner. The entry script waits until all are discovered, shows progress (planner
phase / iteration / R_ave; flight sim time / horizon), waits for `/uav/flight_status`
complete, stops the graph in order (recorder last, so the bag holds everything), then
writes OUT/metrics.json and OUT/figures/ and judges the flight against its bounds
(isac_bringup.verdict): "done" (exit 0), or "completed with violations: ..." (exit 3).
If any process dies, or on SIGINT/SIGTERM, the others are stopped, the bag is closed, and the exit code is non-zero; OUT/FAILED then says
why (a complete run has OUT/metrics.json and no FAILED).
"""
from __future__ import annotations

import argparse
import collections
import math
import os
import shlex
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Optional

import yaml

from isac_common import topics
from isac_common.qos import qos_for, qos_of_kind
from isac_common.simtime import plan_time
from isac_common.cliargs import ArgumentParser, checked, output_dir_error
from isac_common.units import dbm_to_w

from isac_planner import schemes

from .lifeline import PARENT_PID_ENV, ParentWatch, expected_parent, preexec_die_with_parent
from .paths import config_dir

NODES = ('recorder', 'isac_beamformer', 'sensing_monitor', 'visualizer', 'isac_world', 'plant', 'planner')
EXECUTABLES = {
    'recorder': ('isac_bringup', 'recorder'),
    'isac_beamformer': ('isac_beamformer', 'beamformer'),
    'sensing_monitor': ('isac_beamformer', 'sensing_monitor'),
    'visualizer': ('isac_bringup', 'visualizer'),   # /isac/markers (RViz/Foxglove), recorded
    'isac_world': ('isac_world', 'world'),          # ground truth of the users and their reports
    'plant': ('uav_dynamics_sim', 'plant'),
    'planner': ('isac_planner', 'planner'),
    'live': ('isac_live', 'live'),   # --live: the graph served to Foxglove (isac_bringup.live)
}
# Parameters the mission sets itself (not in the defaults files).
MISSION_SET = {'scenario', 'output', 'provenance'}


def node_name(name: str, namespace: str = topics.ROOT) -> str:
    """The fully qualified name of the mission's node ``name`` in ``namespace`` (``/uav1/plant``)."""
    return topics.qualified(name, namespace)


def graph_conflicts(node_names: list[str], ours: tuple[str, ...], started: set[str]) -> list[str]:
    """Fully qualified names of the mission's nodes that another graph in the same ROS domain also
    uses: a node of ``ours`` seen twice once this mission has started it, or seen at all before it
    has.  ``node_names``, ``ours`` and ``started`` are fully qualified (namespace + name): a graph
    under another namespace is no conflict, its topics are its own."""
    counts = collections.Counter(node_names)
    return sorted(n for n in ours if counts[n] > (1 if n in started else 0))


class MissionError(Exception):
    """A one-line error for the user (exit code 2: bad input; 1: the run failed)."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


def namespaced_params(params: dict, namespace: str) -> dict:
    """``params`` (node name -> ``ros__parameters``) keyed by the nodes' fully qualified names in
    ``namespace``: what a node started there with ``--params-file`` reads."""
    return {node_name(node, namespace): body for node, body in params.items()}


def install_prefix() -> Path:
    from ament_index_python.packages import get_package_prefix
    return Path(get_package_prefix('isac_bringup')).parent


# -- parameters ----------------------------------------------------------------------------
def _load_yaml(path: Path, what: str) -> Any:
    """A params file through the project's one defensive reader (isac_common.files)."""
    from isac_common.errors import InputError
    from isac_common.files import read_mapping
    try:
        return read_mapping(path, what=what, allow_empty=True)
    except InputError as exc:
        raise MissionError(f'{what} {exc}') from None


def _same_type(default: Any, value: Any) -> bool:
    if isinstance(default, bool) or isinstance(value, bool):
        return isinstance(default, bool) and isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float))
    if isinstance(default, list):
        return isinstance(value, list) and all(_same_type(default[0], v) for v in value) if default else isinstance(value, list)
    return type(default) is type(value)


def merge_params(defaults: dict, override: dict, source: str) -> dict:
    """Merge a user's params file over the defaults, refusing unknown nodes/keys and wrong types."""
    merged = {n: {'ros__parameters': dict(v.get('ros__parameters', {}))} for n, v in defaults.items()}
    if not isinstance(override, dict):
        raise MissionError(f'params file {source}: expected `node_name: ros__parameters: ...` mappings')
    for node, body in override.items():
        if node not in merged:
            raise MissionError(f"params file {source}: unknown node {node!r} (nodes: {', '.join(merged)})")
        if not isinstance(body, dict) or set(body) != {'ros__parameters'} or not isinstance(body['ros__parameters'], dict):
            raise MissionError(f'params file {source}: node {node!r} must hold exactly `ros__parameters: {{...}}`')
        known = merged[node]['ros__parameters']
        for key, value in body['ros__parameters'].items():
            if key in MISSION_SET:
                raise MissionError(f'params file {source}: {node}.{key} is set by `isac mission` itself')
            if key not in known:
                raise MissionError(f"params file {source}: unknown parameter {node}.{key} "
                                   f"(known: {', '.join(sorted(known))})")
            if not _same_type(known[key], value):
                raise MissionError(f'params file {source}: {node}.{key} must be of type '
                                   f'{type(known[key]).__name__}, got {value!r}')
            if isinstance(known[key], float) and isinstance(value, int) and abs(value) > sys.float_info.max:
                # an integer literal beyond any float (YAML reads 1 followed by 400 zeros as an int)
                raise MissionError(f'params file {source}: {node}.{key} must be a float, got an integer of '
                                   f'{len(str(abs(value)))} digits (beyond the largest float)')
            known[key] = float(value) if isinstance(known[key], float) else value
    return merged


def user_params(override: dict, node: str) -> dict:
    """The parameters a user's params file sets for ``node`` (empty without a file)."""
    body = override.get(node) if isinstance(override, dict) else None
    return body.get('ros__parameters', {}) if isinstance(body, dict) else {}


def explicit_value(option: str, given: Any, override: dict, node: str, key: str) -> Any:
    """The value of a parameter that an option and the params file may both set: the option's
    when given, else the file's, else None (the defaults file's stays); both given and
    different is refused (no option's default ever replaces what the user wrote)."""
    written = user_params(override, node)
    if given is not None and key in written and written[key] != given:
        raise MissionError(f'{option} {given} conflicts with {node}.{key}: {written[key]!r} in the params file '
                           '(give one of them)')
    return given if given is not None else written.get(key)


def check_node_params(params: dict, scenario: Any = None) -> None:
    """Every node's parameters through the node's own validators (the ones it runs at start),
    so a bad value is refused here, before any process is started (with ``scenario``, also the
    plant's physics and control rates against its vehicle)."""
    from isac_beamformer.request_queue import check_service_limits
    from isac_common.errors import InputError
    from isac_common.limits import Limits
    from isac_planner.options import PlannerOptions
    from isac_planner.replan_session import ReplanSettings, check_planner_config
    from uav_dynamics_sim.controller import TrackerGains
    from uav_dynamics_sim.disturbances import Disturbances

    # a parameter the defaults file leaves out has the node's declared default (the same sources)
    fallback = {'planner': {'workers': PlannerOptions().beamform_workers,
                            **{name: default for name, default, _ in ReplanSettings.parameters()}},
                'plant': {name: default for name, default, _ in TrackerGains.parameters()}}

    def getter(node: str) -> Any:
        values = {**fallback.get(node, {}), **params[node]['ros__parameters']}
        return lambda name: values[name]
    node = 'plant'
    try:
        plant = getter('plant')
        Disturbances.from_params(plant)
        TrackerGains.from_params(plant, float(plant('control_rate_hz')))
        rtf = plant('real_time_factor')
        if isinstance(rtf, bool) or not isinstance(rtf, (int, float)) or not rtf >= 0 or not math.isfinite(rtf):
            raise ValueError(f'real_time_factor must be a finite number >= 0, not {rtf!r}')
        if scenario is not None:
            import numpy as np
            from uav_dynamics_sim.plant import PlantSimulator
            PlantSimulator(np.zeros(10), scenario.vehicle_params(), None, physics_rate_hz=float(plant('physics_rate_hz')))
        node = 'planner'
        planner = getter('planner')
        PlannerOptions.from_params(planner)
        check_planner_config(planner('scheme'), planner('replan'), ReplanSettings.from_params(planner))
        node = 'isac_beamformer'
        bf = getter('isac_beamformer')
        check_service_limits(bf('max_concurrent_requests'), bf('max_queued_requests'), bf('max_queue_wait_s'),
                             bf('max_request_s'))
        node = 'isac_world'
        from isac_common.reports import model_from_params
        world = getter('isac_world')
        model_from_params(world)
        from isac_common.seeds import stream
        stream(world('seed'), 'world.reports')   # the seed's range, as the node checks it
        rate = world('truth_rate_hz')
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
            raise ValueError(f'truth_rate_hz must be a finite number > 0, not {rate!r}')
        timeout = world('task_service_timeout_s')
        if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not math.isfinite(timeout) or timeout <= 0:
            raise ValueError(f'task_service_timeout_s must be a finite number > 0, not {timeout!r}')
        if world('tasks_file'):
            from isac_common.task_requests import load_task_requests
            load_task_requests(world('tasks_file'))
        if scenario is not None:   # the profile and the scenario's own tracks (refused together)
            from isac_common.world import build_world
            build_world(scenario, world('world'), world('seed'))
        node = 'recorder'
        from .bag_io import STORAGES
        if params['recorder']['ros__parameters'].get('storage', 'mcap') not in STORAGES:
            raise ValueError(f'storage must be one of {", ".join(STORAGES)}, not '
                             f'{params["recorder"]["ros__parameters"]["storage"]!r}')
        for name, body in params.items():
            node = name
            limits = {k: v for k, v in body['ros__parameters'].items() if k in Limits.__dataclass_fields__}
            Limits(**limits)
    except (ValueError, TypeError, InputError) as exc:
        raise MissionError(f'parameter of {node}: {exc}') from None


# -- processes -------------------------------------------------------------------------------
class Child:
    """A node process whose output goes to OUT/logs/NAME.log; the last lines are kept.

    In a session of its own (a terminal's Ctrl-C reaches the mission, which stops the nodes in
    order), and killed by the kernel if the mission dies without stopping it
    (``lifeline.preexec_die_with_parent``: SIGKILL; the recorder re-arms SIGTERM for itself so
    that its bag is closed). Construct it from the mission's main thread (the kernel ties that
    signal to the thread that forked)."""

    def __init__(self, name: str, cmd: list[str], log_path: Path, env: dict[str, str]) -> None:
        self.name = name
        self.tail: collections.deque[str] = collections.deque(maxlen=40)
        self.log = open(log_path, 'w', buffering=1)
        self.popen = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                      bufsize=1, env=env, start_new_session=True,
                                      preexec_fn=preexec_die_with_parent(signal.SIGKILL))
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self) -> None:
        for line in self.popen.stdout:
            self.log.write(line)
            self.tail.append(line.rstrip('\n'))
        self.popen.stdout.close()

    def poll(self) -> Optional[int]:
        return self.popen.poll()

    def stop(self, sigint_timeout: float = 10.0) -> int:
        for sig, wait in ((signal.SIGINT, sigint_timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.popen.poll() is not None:
                break
            try:
                self.popen.send_signal(sig) if sig != signal.SIGKILL else os.killpg(self.popen.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.popen.wait(wait)
            except subprocess.TimeoutExpired:
                continue
        self.thread.join(2.0)
        self.log.close()
        return self.popen.returncode


class Watcher:
    """A graph-watching node of the entry script: discovery, progress and the flight status."""

    def __init__(self, namespace: str = topics.ROOT) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        from isac_msgs.msg import BeamPatternGain, CommRates, FlightStatus, PlannerStatus
        from rosgraph_msgs.msg import Clock
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, args=[], signal_handler_options=rclpy.SignalHandlerOptions.NO)
        # in the graph's namespace: the table's relative names resolve to the graph's topics
        self.node = rclpy.create_node('isac_mission', namespace=namespace, context=self.context)
        self.status: Any = None
        self.flight: Any = None
        self.sim_time = 0.0
        self.events: collections.deque = collections.deque()
        self.node.create_subscription(PlannerStatus, topics.PLANNER_STATUS, self._on_status, qos_for(topics.PLANNER_STATUS))
        self.node.create_subscription(FlightStatus, topics.FLIGHT_STATUS, self._on_flight, qos_for(topics.FLIGHT_STATUS))
        self.node.create_subscription(Clock, topics.CLOCK, self._on_clock, qos_for(topics.CLOCK))
        # the sensing monitor's progress: plan time of its latest gain and rate samples
        self.monitor_t = {topics.BEAM_PATTERN_GAIN: -math.inf, topics.COMM_RATES: -math.inf}
        for msgtype, topic in ((BeamPatternGain, topics.BEAM_PATTERN_GAIN), (CommRates, topics.COMM_RATES)):
            self.node.create_subscription(msgtype, topic, lambda m, tp=topic: self._on_monitor(tp, m),
                                          qos_for(topic))
        # the visualizer's progress: plan time of its latest scene (latched /isac/markers)
        from visualization_msgs.msg import MarkerArray
        self.markers_t = -math.inf
        self.node.create_subscription(MarkerArray, topics.MARKERS, self._on_markers, qos_of_kind(topics.LATCHED))
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = False
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:
                if self._stop:
                    return
                raise

    def _on_status(self, m: Any) -> None:
        self.status = m
        self.events.append(('status', m))

    def _on_flight(self, m: Any) -> None:
        self.flight = m
        self.events.append(('flight', m))

    def _on_clock(self, m: Any) -> None:
        self.sim_time = plan_time(m.clock)

    def _on_monitor(self, topic: str, m: Any) -> None:
        self.monitor_t[topic] = max(self.monitor_t[topic], plan_time(m.header.stamp))

    def _on_markers(self, m: Any) -> None:
        if m.markers:
            self.markers_t = max(self.markers_t, plan_time(m.markers[0].header.stamp))

    def monitor_caught_up(self, t_end: float) -> bool:
        """True once the sensing monitor has published gains and rates up to plan time t_end."""
        return all(t >= t_end - 1e-6 for t in self.monitor_t.values())

    def nodes(self) -> set[str]:
        """Fully qualified names of the nodes discovered in the domain."""
        return set(self.node.get_fully_qualified_node_names())

    def close(self) -> None:
        self._stop = True
        self.thread.join(2.0)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.context)


class Mission:
    def __init__(self, args: argparse.Namespace) -> None:
        self.args = args
        self.out = Path(args.out) if args.out is not None else None   # default: set by prepare (the scheme)
        self.children: dict[str, Child] = {}
        self.interrupted: Optional[int] = None
        self.parent_lost: Optional[int] = None    # pid of the parent process, once it is gone
        self.stopped = False
        self.domain_hold: Any = None              # socket holding the --domain auto reservation
        self.namespace = topics.normalize_namespace(getattr(args, 'namespace', topics.ROOT))

    def say(self, text: str) -> None:
        print(f'[mission] {text}', flush=True)

    def use_plan_cache(self, cache_dir: Path, scenario_file: Path, params: dict) -> None:
        """Point the planner at the plan cache under this plan's key (isac_planner.plan_cache)."""
        from isac_planner import plan_cache
        if cache_dir.exists() and not cache_dir.is_dir():
            raise MissionError(f'--plan-cache {cache_dir}: not a directory')
        try:
            cache_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise MissionError(f'--plan-cache {cache_dir}: {exc.strerror or exc}')
        planner, beamformer = params['planner']['ros__parameters'], params['isac_beamformer']['ros__parameters']
        key = plan_cache.cache_key(scenario_file.read_text(), planner, beamformer, plan_cache.planning_code_digest())
        planner['plan_cache_dir'], planner['plan_cache_key'] = str(cache_dir.resolve()), key
        hit = plan_cache.entry_path(cache_dir, key).is_file()
        self.say(f'plan cache {cache_dir}: key {key[:12]} ({"cached plan" if hit else "not cached: planning"})')

    # -- set-up --------------------------------------------------------------------------
    def prepare(self) -> None:
        from isac_common.scenario import ScenarioError, load_scenario
        a = self.args
        if not (math.isfinite(a.timeout) and a.timeout > 0):
            raise MissionError(f'--timeout must be a finite number of seconds > 0, not {a.timeout:g}')
        if getattr(a, 'plan_cache', None) and Path(a.plan_cache).exists() and not Path(a.plan_cache).is_dir():
            raise MissionError(f'--plan-cache {a.plan_cache}: not a directory')
        try:
            scn = load_scenario(a.scenario)
            if a.theta_th_dbm is not None:
                if not math.isfinite(a.theta_th_dbm):
                    raise MissionError('--theta-th-dbm must be a finite number')
                scn = scn.with_threshold(dbm_to_w(a.theta_th_dbm))
        except ScenarioError as exc:   # one line naming the file and the field
            raise MissionError(str(exc) if exc.source else f'scenario {a.scenario}: {exc}')
        self.scenario = scn
        defaults = _load_yaml(config_dir() / 'mission.yaml', 'default params file')
        override = _load_yaml(Path(a.params), 'params file') if a.params else {}
        params = merge_params(defaults, override, a.params or '')
        from isac_bringup.verdict import VerdictError, bounds_from_params
        try:   # the flight verdict's bounds, refused before anything starts
            self.bounds = bounds_from_params(params, f'params file {a.params}' if a.params else 'default params')
        except VerdictError as exc:
            raise MissionError(str(exc))
        # an option sets its parameter only when given; what the params file says stays otherwise
        for option, given, node, key in (('--beam-mode', a.beam_mode, 'isac_beamformer', 'beam_mode'),
                                         ('--scheme', a.scheme, 'planner', 'scheme'),
                                         ('--seed', a.seed, 'plant', 'seed'),
                                         ('--seed', a.seed, 'isac_world', 'seed'),
                                         ('--world', a.world, 'isac_world', 'world'),
                                         ('--storage', a.storage, 'recorder', 'storage')):
            value = explicit_value(option, given, override, node, key)
            if value is not None:
                params[node]['ros__parameters'][key] = value
        if 'seed' not in user_params(override, 'isac_world'):
            # one mission seed: the world's streams follow the plant's seed (option or params file)
            params['isac_world']['ros__parameters']['seed'] = params['plant']['ros__parameters']['seed']
        world_params = params['isac_world']['ros__parameters']
        self.true_world = world_params['world']     # the world the truth is (the oracle flies it as tracks)
        if getattr(a, 'oracle', False):
            scn = self.oracle_scenario(scn, world_params)
            self.scenario = scn
            world_params['world'] = 'static'        # the scenario's tracks are the world (build_world)
        if getattr(a, 'tasks', None) is not None:
            from isac_common.errors import InputError
            from isac_common.task_requests import load_task_requests
            try:   # one line naming the file and the field
                load_task_requests(a.tasks)
            except InputError as exc:
                raise MissionError(f'--tasks {exc}') from None
            tasks_file = explicit_value('--tasks', str(Path(a.tasks).resolve()), override, 'isac_world', 'tasks_file')
            world_params['tasks_file'] = tasks_file
        a.scheme = params['planner']['ros__parameters']['scheme']
        try:
            spec = schemes.get(a.scheme)
        except schemes.SchemeError as exc:
            raise MissionError(f'planner.scheme: {exc}')
        if self.out is None:
            self.out = Path(f'out/mission-{a.scheme}-{time.strftime("%Y%m%d-%H%M%S")}')
            a.out = str(self.out)
        if output_dir_error(self.out):
            raise MissionError(output_dir_error(self.out))
        if getattr(a, 'online', False):
            # the online mission: real time (1 sim s per wall s), no lock-step, receding-horizon replans
            if spec.replan is None:
                able = ' or '.join(s.name for s in schemes.specs(strict=False) if s.replan is not None)
                raise MissionError(f'--online replans a dynamic plan: use --scheme {able} ({a.scheme} cannot replan)')
            for node, key, value in (('plant', 'real_time_factor', 1.0), ('plant', 'lock_step', False),
                                     ('planner', 'replan', 'receding')):
                params[node]['ros__parameters'][key] = explicit_value('--online sets', value, override, node, key)
            if 'gain_margin' not in override.get('planner', {}).get('ros__parameters', {}):
                from isac_planner.options import ONLINE_GAIN_MARGIN
                params['planner']['ros__parameters']['gain_margin'] = ONLINE_GAIN_MARGIN
        if getattr(a, 'disturbance', None):
            # a named profile (config/disturbances.yaml) sets every plant disturbance parameter
            from isac_bringup.disturbances import DisturbanceError, resolve
            try:
                profile = resolve(a.disturbance).plant_params()
            except DisturbanceError as exc:
                raise MissionError(str(exc))
            for key, value in profile.items():
                explicit_value(f'--disturbance {a.disturbance} sets', value, override, 'plant', key)
            params['plant']['ros__parameters'].update(profile)
        if a.port is not None and not a.live:
            raise MissionError('--port is the live view\'s: use it with --live')
        if a.live:
            live = params['live']['ros__parameters']
            port = explicit_value('--port', a.port, override, 'live', 'port')
            if port is not None:
                live['port'] = port
            from .live import port_problem
            problem = port_problem(int(live['port']), live['host'])
            if problem:
                raise MissionError(problem)
            a.port = live['port']
        check_node_params(params, scn)
        self.check_feasible_thresholds()
        self.choose_domain()
        if self.out.exists() and any(self.out.iterdir()):
            raise MissionError(f'output directory {self.out} is not empty; choose another --out or remove it')
        (self.out / 'logs').mkdir(parents=True, exist_ok=True)
        scenario_file = self.out / 'scenario.yaml'
        scenario_file.write_text(yaml.safe_dump(scn.to_dict(), sort_keys=False))
        for node in NODES:   # not the mission's own section (isac_mission)
            params[node]['ros__parameters']['scenario'] = str(scenario_file.resolve())
        if params['isac_world']['ros__parameters'].get('tasks_file'):   # the run's own copy, as the scenario
            tasks_copy = self.out / 'tasks.yaml'
            tasks_copy.write_bytes(Path(params['isac_world']['ros__parameters']['tasks_file']).read_bytes())
            params['isac_world']['ros__parameters']['tasks_file'] = str(tasks_copy.resolve())
        params['recorder']['ros__parameters']['output'] = str((self.out / 'bag').resolve())
        if getattr(a, 'plan_cache', None):
            self.use_plan_cache(Path(a.plan_cache), scenario_file, params)
        provenance_file = self.out / 'provenance.yaml'   # the recorder stores it in the bag
        params['recorder']['ros__parameters']['provenance'] = str(provenance_file.resolve())
        self.params_file = self.out / 'params.yaml'
        self.params_file.write_text(yaml.safe_dump(params, sort_keys=False))
        self.node_params_file = self.params_file
        if self.namespace != topics.ROOT:
            # a params file's node key matches the node's fully qualified name ('planner' is
            # '/planner'): the nodes under the namespace read the same values under their own keys
            # (params.yaml stays the run's record, as the analysis reads it)
            self.node_params_file = self.out / 'params.namespaced.yaml'
            self.node_params_file.write_text(yaml.safe_dump(namespaced_params(params, self.namespace),
                                                            sort_keys=False))
        from . import provenance
        record = provenance.mission_record('isac mission ' + shlex.join(a.argv), scn.name, scenario_file,
                                           self.params_file, params['plant']['ros__parameters'].get('seed', 0),
                                           getattr(a, 'disturbance', None),
                                           self.true_world)
        provenance.write_request(provenance_file, record, [scenario_file, self.params_file])
        self.beam_mode = params['isac_beamformer']['ros__parameters']['beam_mode']
        self.world = (f'{self.true_world} as the oracle\'s tracks' if getattr(a, 'oracle', False)
                      else params['isac_world']['ros__parameters']['world'])

    def oracle_scenario(self, scn: Any, world_params: dict) -> Any:
        """--oracle: the scenario with the world's true future tracks as its ``user_tracks`` (the
        plan knows them), refused for what has none to know or cannot carry them."""
        from isac_common.errors import InputError
        from isac_common.world import oracle_tracks
        if getattr(self.args, 'online', False):
            raise MissionError('--oracle plans once with the true future tracks: it does not take --online')
        if scn.user_tracks:
            raise MissionError(f'--oracle: scenario {self.args.scenario} has its own user_tracks (the plan knows them)')
        try:
            tracks = oracle_tracks(scn, world_params['world'], world_params['seed'])
            return scn.replace(user_tracks=[t.to_dict() for t in tracks])
        except (InputError, ValueError) as exc:
            raise MissionError(f'--oracle: {exc}') from None

    def choose_domain(self) -> None:
        """--domain N: the mission's ROS domain; auto: a free one, held for the mission's lifetime
        (isac_bringup.domains, the reservation the tests and sweep cells use); none: the caller's."""
        from .domains import MAX_DOMAIN_ID, reserve_domain
        d = getattr(self.args, 'domain', None)
        if d is None:
            self.domain = int(os.environ.get('ROS_DOMAIN_ID', '0') or 0)
            return
        if d == 'auto':
            try:
                self.domain, self.domain_hold = reserve_domain(range(1, MAX_DOMAIN_ID + 1))
            except RuntimeError as exc:
                raise MissionError(f'--domain auto: {exc}', code=1)
        else:
            try:
                self.domain = int(d)
            except ValueError:
                raise MissionError(f"--domain must be 'auto' or an integer 0..{MAX_DOMAIN_ID}, not {d!r}")
            if not 0 <= self.domain <= MAX_DOMAIN_ID:
                raise MissionError(f'--domain must be in 0..{MAX_DOMAIN_ID}, not {self.domain}')
        os.environ['ROS_DOMAIN_ID'] = str(self.domain)   # the watcher and every child process

    def check_graph_alone(self, watcher: 'Watcher', started: set[str], lease_s: float = 25.0,
                          settle_s: float = 2.0) -> None:
        """Refuse to run beside another mission graph in the same domain: their latched plans,
        odometry and beams would cross (a recorder would record both).  A killed process's nodes
        stay listed until its DDS participant's lease runs out (Fast DDS default 20 s), so a clash
        is final only once it has outlived ``lease_s``.  No clash is final only after ``settle_s``
        of discovery: "graph up" may have counted the other graph's node of a name as ours before
        our own was discovered (seen once in a fresh-clone run: the clash went unnoticed)."""
        now = time.monotonic()
        deadline, settled = now + lease_s, now + settle_s
        said = False
        while True:
            clash = graph_conflicts(watcher.node.get_fully_qualified_node_names(),
                                    tuple(node_name(n, self.namespace) for n in NODES),
                                    {node_name(n, self.namespace) for n in started})
            if (not clash and time.monotonic() >= settled) or (clash and time.monotonic() > deadline):
                break
            if not clash:
                self.sleep(0.25)
                continue
            if not said:
                self.say(f'nodes {", ".join(clash)} of another graph are listed in ROS domain {self.domain}; '
                         f'waiting up to {lease_s:.0f} s in case they are a dead process\'s')
                said = True
            self.sleep(0.5)
        if clash:
            raise MissionError(f'another ISAC graph runs in ROS domain {self.domain} (its nodes '
                               f'{", ".join(clash)} are discovered there): run this mission with --domain auto, '
                               'another ROS_DOMAIN_ID or another --namespace', code=1)

    def check_feasible_thresholds(self) -> None:
        """Refuse a threshold no beam can reach anywhere near the route, before starting."""
        import numpy as np
        scn = self.scenario
        # Upper bound of the received gain (12) at any target: b^H S b <= |b|^2 tr(S) = N P_max,
        # and the distance is at least the altitude.
        bound = scn.num_antennas * scn.p_max_w / scn.altitude ** scn.path_loss_exponent
        worst = float(np.max(scn.gain_thresholds_w))
        if worst > bound:
            raise MissionError(f'gain threshold {worst:.3g} W exceeds what any beam can deliver '
                               f'({bound:.3g} W with all {scn.p_max_w} W on one target from straight above)')

    def command(self, name: str) -> list[str]:
        """The command line of the graph's node ``name``: its executable and ``--ros-args``."""
        pkg, exe = EXECUTABLES[name]
        cmd = [str(install_prefix() / pkg / 'lib' / pkg / exe), '--ros-args', '-r', f'__node:={name}']
        if self.namespace != topics.ROOT:
            # the graph's namespace; rclpy's time source (use_sim_time) follows the graph's clock
            cmd += ['-r', f'__ns:={self.namespace}',
                    '-r', f'{topics.qualified(topics.CLOCK)}:={topics.qualified(topics.CLOCK, self.namespace)}']
        return cmd + ['--params-file', str(self.node_params_file)]

    def start(self, name: str) -> Child:
        cmd = self.command(name)
        env = dict(os.environ, PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0')
        child = Child(name, cmd, self.out / 'logs' / f'{name}.log', env)
        self.children[name] = child
        return child

    # -- run -------------------------------------------------------------------------------
    def check_children(self) -> None:
        for name, c in self.children.items():
            code = c.poll()
            if code is not None:
                c.thread.join(2.0)
                tail = '\n'.join(f'    {l}' for l in list(c.tail)[-15:])
                raise MissionError(f'process {name} died (exit code {code}); its last output:\n{tail}', code=1)

    def wait_discovered(self, watcher: Watcher, names: list[str], timeout: float) -> None:
        deadline = time.monotonic() + timeout
        while True:
            self.check_children()
            found = watcher.nodes()
            missing = [n for n in names if node_name(n, self.namespace) not in found]
            if not missing:
                return
            if time.monotonic() > deadline:
                raise MissionError(f'nodes not discovered within {timeout:.0f} s: {", ".join(missing)}', code=1)
            self.sleep(0.1)

    def wait_live_url(self, timeout: float) -> str:
        """The live node's ``ws://HOST:PORT`` as it prints it (the port it took, with --port 0)."""
        deadline = time.monotonic() + timeout
        while True:
            self.check_children()
            for line in list(self.children['live'].tail):
                if line.startswith('live: serving '):
                    return line.split()[2]
            if time.monotonic() > deadline:
                raise MissionError(f'the live node did not start serving within {timeout:.0f} s', code=1)
            self.sleep(0.05)

    def sleep(self, s: float) -> None:
        if self.interrupted is not None:
            raise KeyboardInterrupt
        time.sleep(s)

    def run(self) -> int:
        if self.interrupted is not None:   # e.g. the parent died while the inputs were prepared
            raise KeyboardInterrupt
        t0 = time.monotonic()
        if getattr(self.args, 'domain', None) is not None:
            self.say(f'ROS domain {self.domain} (export ROS_DOMAIN_ID={self.domain} to talk to this graph)')
        if self.namespace != topics.ROOT:
            self.say(f'namespace {self.namespace}: topics {topics.qualified(topics.SCENARIO, self.namespace)}, ... '
                     f'(isac topic echo {topics.ODOMETRY} --namespace {self.namespace})')
        watcher = Watcher(self.namespace)
        timings: dict[str, float] = {}
        try:
            # the recorder first: everything after it is in the bag (latched topics anyway)
            graph = ['recorder', 'isac_beamformer', 'sensing_monitor', 'visualizer', 'isac_world', 'plant']
            if self.args.live:
                graph.append('live')
            for name in graph:
                self.start(name)
            self.wait_discovered(watcher, graph, 60.0)
            self.check_graph_alone(watcher, set(self.children))
            if self.args.live:
                self.say(f'live view: {self.wait_live_url(60.0)} (Foxglove: Open connection -> Foxglove WebSocket)')
            self.say(f'graph up ({time.monotonic() - t0:.1f} s): recorder, isac_beamformer, sensing_monitor, '
                     f'visualizer, isac_world ({self.world}), plant; starting the planner ({self.args.scheme}, beams {self.beam_mode})')
            t_plan = time.monotonic()
            self.start('planner')
            deadline = t0 + self.args.timeout
            last_print, last_frac = 0.0, -1
            planned = False
            while True:
                self.check_children()
                while watcher.events:
                    kind, m = watcher.events.popleft()
                    if kind == 'status':
                        if m.phase == 'failed':
                            from isac_planner.results import INFEASIBLE_PLAN_PREFIX
                            if not (self.args.fly_infeasible and m.message.startswith(INFEASIBLE_PLAN_PREFIX)):
                                raise MissionError(f'planner failed: {m.message}', code=1)
                            # the plan is on the latched topics; the user asked to fly it anyway
                            self.say(f'warning: --fly-infeasible: flying a plan that fails its acceptance test '
                                     f'({m.message[len(INFEASIBLE_PLAN_PREFIX):]})')
                            planned = True
                            timings['planning_wall_s'] = time.monotonic() - t_plan
                            t_fly = time.monotonic()
                            continue
                        now = time.monotonic()
                        if m.phase == 'sensing_task':      # a task decision (planner_node), not planning progress
                            self.say(f'sensing task {m.outer_iteration} {m.replan_outcome}: {m.message}')
                            continue
                        if m.phase in ('done', 'beamforming') or now - last_print > 2.0:
                            last_print = now
                            self.say(f'plan {m.scheme}: {m.phase:<12} outer {m.outer_iteration} inner '
                                     f'{m.inner_iteration:<3} R_ave {m.avg_rate:8.4f} bits/s/Hz  '
                                     f'mu {m.penalty:8.3g}  violation {m.max_constraint_violation:8.3g}  '
                                     f'({m.elapsed_s:6.1f} s)')
                        if m.phase == 'done':
                            self.say(f'plan {m.scheme}: {m.message}')
                            planned = True
                            timings['planning_wall_s'] = time.monotonic() - t_plan
                            t_fly = time.monotonic()
                    elif kind == 'flight':
                        if m.state == 'aborted':
                            raise MissionError(f'flight aborted: {m.message}', code=1)
                        if m.state == 'complete':
                            timings['flight_wall_s'] = time.monotonic() - (t_fly if planned else t_plan)
                            self.say(f'flight complete: t = {m.t:.2f} s, final position error '
                                     f'{m.final_position_error_m:.3f} m, rotors saturated '
                                     f'{m.saturation_time_s:.2f} s')
                            self.wait_monitor(watcher, float(m.t))
                            return self.finish(watcher, timings)
                        if m.state == 'waiting' and m.message.startswith('rejected'):
                            raise MissionError(f'plant {m.message}', code=1)
                if planned and watcher.flight is not None and watcher.flight.state == 'flying':
                    horizon = watcher.flight.horizon_s or self.scenario.horizon_s
                    frac = int(10 * watcher.sim_time / horizon)
                    if frac != last_frac and frac >= 0:
                        last_frac = frac
                        self.say(f'flight: {watcher.sim_time:6.2f} / {horizon:.2f} s sim time')
                if time.monotonic() > deadline:
                    raise MissionError(f'mission not complete within --timeout {self.args.timeout:.0f} s', code=1)
                self.sleep(0.05)
        finally:
            self.shutdown()
            watcher.close()

    def wait_monitor(self, watcher: 'Watcher', t_end: float, timeout_s: float = 60.0) -> None:
        """Before the graph stops: let the sensing monitor and the visualizer work off their
        queues (loaded, they run seconds behind the plant; stopping them first would cut the
        bag's last gains, rates and the last slot's scene)."""
        deadline = time.monotonic() + timeout_s
        last_slot_start = t_end - self.scenario.slot_duration_s
        while not (watcher.monitor_caught_up(t_end) and watcher.markers_t >= last_slot_start - 1e-6):
            self.check_children()
            if time.monotonic() > deadline:
                self.say(f'warning: the sensing monitor / visualizer had not reached t = {t_end:.2f} s '
                         f'after {timeout_s:.0f} s; their last samples are missing from the bag')
                return
            self.sleep(0.05)

    def shutdown(self) -> None:
        if self.stopped:
            return
        self.stopped = True
        # in order: the producers first, the recorder last so that the bag is complete
        for name in ('planner', 'plant', 'isac_world', 'sensing_monitor', 'isac_beamformer', 'visualizer', 'live',
                     'recorder'):
            c = self.children.get(name)
            if c is not None:
                code = c.stop(sigint_timeout=30.0 if name == 'recorder' else 10.0)
                if code not in (0, None) and name == 'recorder':
                    self.say(f'warning: recorder exited with {code}; see {self.out}/logs/recorder.log')
        live = self.children.get('live')
        if live is not None:
            for line in list(live.tail)[-10:]:
                if line.startswith('live status '):
                    self.say(line)   # the live view's counters (drops included): docs/CONTRACTS.md
        rec = self.children.get('recorder')
        if rec is not None:
            for line in list(rec.tail)[-25:]:
                if 'messages' in line or 'recorded' in line:
                    self.say(f'recorder: {line.split("]: ")[-1]}')

    def finish(self, watcher: Watcher, timings: dict[str, float]) -> int:
        self.shutdown()
        # wall times have one source: metrics.json (planner clock and bag receive times)
        if self.args.no_analysis:
            self.say(f'bag: {self.out / "bag"} (analysis skipped)')
            return self.conclude(watcher)
        from isac_bringup import analyze
        code = analyze.main([str(self.out / 'bag'), '--out', str(self.out),
                             '--figure-formats', ','.join(self.args.figure_formats)])
        if code != 0:
            raise MissionError(f'analysis of {self.out / "bag"} failed (exit {code})', code=1)
        from .bag_io import Attachment, BagError, attach
        try:   # the bag carries its result
            attach(self.out / 'bag', [Attachment('metrics.json', (self.out / 'metrics.json').read_bytes(),
                                                 'application/json')])
        except (BagError, OSError) as exc:
            self.say(f'warning: metrics.json not attached to the bag: {exc}')
        return self.conclude(watcher)

    def conclude(self, watcher: Watcher) -> int:
        """The flight verdict (isac_bringup.verdict): exit 0 done, 3 completed with violations.
        From metrics.json; with --no-analysis from the plant's completion report alone (final
        error, saturation: the same numbers metrics.json would carry), sensing not judged."""
        from isac_bringup.verdict import PLANT_BOUNDS, describe, judge
        from isac_common.cliargs import FLIGHT_VIOLATIONS
        if self.args.no_analysis:
            f = watcher.flight
            verdict = judge({'final_position_error_m': f.final_position_error_m,
                             'saturation_time_s': f.saturation_time_s,
                             'horizon_s': f.horizon_s or self.scenario.horizon_s}, self.bounds, only=PLANT_BOUNDS)
            where = f'bag {self.out / "bag"}; `isac analyze {self.out}` judges the sensing bound too'
        else:
            import json
            verdict = json.loads((self.out / 'metrics.json').read_text())['verdict']
            where = f'{self.out / "metrics.json"}, figures in {self.out / "figures"}'
        self.say(f'{describe(verdict)}: {where}')
        return 0 if verdict['held'] else FLIGHT_VIOLATIONS


def parse_args(argv: list[str]) -> argparse.Namespace:
    ap = ArgumentParser(prog='isac mission', description=__doc__.split('\n\n')[0] + (
        '\nExit codes: 0 done, 2 bad input (nothing started), 1 the run failed (OUT/FAILED says why), '
        '3 completed with violations (flown to the end, a bound of the flight verdict missed: '
        'metrics.json verdict).'))
    ap.add_argument('--scheme', default=None, choices=schemes.names(), type=checked(schemes.check_name),
                    help="the Algorithm 1 scheme, a plugin of isac_planner.schemes (default: the params file's "
                         f'planner.scheme, else {schemes.DEFAULT_SCHEME})')
    ap.add_argument('--scenario', default='paper', help='shipped name (paper, quick) or scenario YAML')
    ap.add_argument('--params', default=None,
                    help='ROS params YAML merged over the scheme defaults (default: none, the defaults only)')
    ap.add_argument('--theta-th-dbm', type=float, default=None,
                    help='gain threshold of every target [dBm] (default: the scenario\'s)')
    ap.add_argument('--beam-mode', choices=('planned', 'online'), default=None,
                    help='beams in force in flight (default: planned, as in the paper)')
    ap.add_argument('--out', default=None, help='output directory (default out/mission-SCHEME-TIME)')
    ap.add_argument('--seed', type=int, default=None,
                    help='the mission seed, 0..2^63-1: the plant disturbances and the world (tracks, reports), each its '
                         "own stream (isac_common.seeds) (default: the params file's plant.seed, else 0)")
    from isac_common.world import world_names
    ap.add_argument('--world', default=None, choices=world_names(), metavar='NAME',
                    help='world profile: ' + ', '.join(world_names()) + ' (isac_common/config/worlds.yaml; '
                         "default: the params file's isac_world.world, else static, the paper)")
    ap.add_argument('--oracle', action='store_true',
                    help="the plan knows the world's true future tracks: OUT/scenario.yaml carries the tracks of "
                         '--world and --seed as its user_tracks, flown with the static profile (the same truth); '
                         'not for --world static or churn, nor with --online')
    ap.add_argument('--tasks', default=None, metavar='FILE',
                    help='YAML "tasks: [...]" of AddSensingTask requests, each with at_s: the world node sends '
                         'each to isac/sensing/add_task at plan time at_s and logs the answer (default: none)')
    ap.add_argument('--disturbance', default=None, metavar='NAME|FILE',
                    help='disturbance profile of the plant (calm, breeze, gusty, gale, storm: '
                         'config/disturbances.yaml) or a YAML file of one profile; a params file that sets one '
                         'of its values otherwise is refused (default: none, the params file\'s)')
    ap.add_argument('--online', action='store_true',
                    help='the online mission: real time (real_time_factor 1, no lock-step) with receding-horizon '
                         'replanning from odometry (planner replan receding; a scheme that replans)')
    ap.add_argument('--domain', default=None, metavar='N|auto',
                    help="ROS domain of the mission's graph (default: ROS_DOMAIN_ID); auto: a free one, "
                         'printed, so that missions on one machine never cross')
    ap.add_argument('--namespace', default=topics.ROOT, metavar='NS',
                    help="ROS namespace of every node and topic of the graph (e.g. uav1: /uav1/isac/scenario), so "
                         'that missions under different namespaces share one ROS domain; the bag records its '
                         "topics and names it (default: '/', topics at /isac/..., /uav/...)")
    ap.add_argument('--live', action='store_true',
                    help='serve the graph to Foxglove over WebSocket while it flies (the isac_live node; '
                         'the address is printed)')
    ap.add_argument('--port', type=int, default=None,
                    help='port of --live (default 8765; 0: a free one, printed)')
    ap.add_argument('--storage', choices=('mcap', 'sqlite3'), default=None, help='bag storage (default mcap)')
    ap.add_argument('--timeout', type=float, default=3600.0, help='wall-time limit of the mission [s]')
    ap.add_argument('--no-analysis', action='store_true', help='record only; skip metrics and figures')
    ap.add_argument('--plan-cache', default=None, metavar='DIR',
                    help='a plan cache: an accepted plan of exactly these inputs (scenario, planner and beamformer '
                         'parameters, planning code) is read from DIR instead of planned again, and a new one '
                         'stored there (isac_planner.plan_cache; default: none, always plan)')
    from isac_bringup.figstyle import add_formats_argument
    add_formats_argument(ap, "the analysis's figure formats")
    ap.add_argument('--fly-infeasible', action='store_true',
                    help='fly a plan that fails the planner\'s acceptance test (default: stop with FAILED)')
    args = ap.parse_args(argv)
    if topics.namespace_error(args.namespace):
        ap.error(f'--namespace {args.namespace!r} is not a ROS namespace: {topics.namespace_error(args.namespace)}')
    args.namespace = topics.normalize_namespace(args.namespace)
    from uav_dynamics_sim.disturbances import MAX_SEED
    if args.seed is not None and not 0 <= args.seed <= MAX_SEED:
        ap.error(f'--seed must be in 0..{MAX_SEED}, not {args.seed}')
    args.argv = list(argv)   # the bag's provenance names the command line
    return args


def main(argv: Optional[list[str]] = None) -> int:
    parent = expected_parent()            # before anything: the starter may die at any time
    os.environ.pop(PARENT_PID_ENV, None)  # not passed on to the nodes
    args = parse_args(list(sys.argv[1:] if argv is None else argv))
    mission = Mission(args)
    try:
        mission.prepare()
    except MissionError as exc:
        print(f'isac mission: error: {exc}', file=sys.stderr)
        return exc.code

    def on_signal(signum: int, _frame: Any) -> None:
        mission.interrupted = signum

    def on_parent_lost(pid: int) -> None:
        mission.parent_lost = pid
        mission.interrupted = signal.SIGTERM

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    # a mission never outlives whoever started it (e.g. a Dask worker killed mid-cell): once the
    # parent is gone the graph is stopped in order, as on SIGTERM (isac_bringup.lifeline)
    watch = ParentWatch(on_parent_lost, parent=parent)
    try:
        return mission.run()
    except MissionError as exc:
        (mission.out / 'FAILED').write_text(str(exc) + '\n')
        print(f'isac mission: error: {exc}', file=sys.stderr)
        print(f'isac mission: logs in {mission.out / "logs"}; the bag {mission.out / "bag"} holds the run '
              'up to the failure', file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        name = signal.Signals(mission.interrupted or signal.SIGINT).name
        why = (f'its parent process {mission.parent_lost} died' if mission.parent_lost is not None
               else f'interrupted by {name}')
        (mission.out / 'FAILED').write_text(f'{why}\n')
        print(f'isac mission: {why}; graph stopped, bag {mission.out / "bag"} closed', file=sys.stderr)
        return 128 + int(mission.interrupted or signal.SIGINT)
    finally:
        watch.stop()
        for s, h in old.items():
            signal.signal(s, h)


if __name__ == '__main__':
    sys.exit(main())
