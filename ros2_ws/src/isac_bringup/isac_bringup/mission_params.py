"""The mission's parameters: the defaults file merged with a user's params file (unknown nodes,
keys and wrong types refused), the options that set parameters, and every node's validators run
before anything starts; :class:`MissionError`, the one-line error of `isac mission`."""
from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

from .mission_processes import node_name


# Parameters the mission sets itself (not in the defaults files).
MISSION_SET = {'scenario', 'output', 'provenance'}


class MissionError(Exception):
    """A one-line error for the user (exit code 2: bad input; 1: the run failed)."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


def namespaced_params(params: dict, namespace: str) -> dict:
    """``params`` (node name -> ``ros__parameters``) keyed by the nodes' fully qualified names in
    ``namespace``: what a node started there with ``--params-file`` reads."""
    return {node_name(node, namespace): body for node, body in params.items()}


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
        from isac_analysis.bag_io import STORAGES
        if params['recorder']['ros__parameters'].get('storage', 'mcap') not in STORAGES:
            raise ValueError(f'storage must be one of {", ".join(STORAGES)}, not '
                             f'{params["recorder"]["ros__parameters"]["storage"]!r}')
        for name, body in params.items():
            node = name
            limits = {k: v for k, v in body['ros__parameters'].items() if k in Limits.__dataclass_fields__}
            Limits(**limits)
    except (ValueError, TypeError, InputError) as exc:
        raise MissionError(f'parameter of {node}: {exc}') from None
