"""The mission's inputs, checked before anything starts: the scenario, the merged parameters and the
options over them, the output directory, the ROS domain, the plan cache (mixed into
:class:`~isac_bringup.mission_graph.Mission`)."""
from __future__ import annotations

import math
import os
import shlex
import time
from pathlib import Path
from typing import Any

import yaml

from isac_common import topics
from isac_common.cliargs import output_dir_error
from isac_common.units import dbm_to_w
from isac_planner import schemes

from .mission_params import (MissionError, _load_yaml, check_node_params, explicit_value, merge_params,
                             namespaced_params, user_params)
from .mission_processes import NODES, WATCHER_NODE
from .paths import config_dir


class MissionInputs:
    """Set-up of :class:`~isac_bringup.mission_graph.Mission`: ``prepare`` and what it calls."""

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
        from isac_analysis.verdict import VerdictError, bounds_from_params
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
        if 'await_status_readers' not in override.get('planner', {}).get('ros__parameters', {}):
            # the planner serves and publishes once the recorder and the watcher read its status:
            # a status sent while they were still being discovered would miss the bag
            params['planner']['ros__parameters']['await_status_readers'] = f'recorder,{WATCHER_NODE}'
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
        from isac_analysis import provenance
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
