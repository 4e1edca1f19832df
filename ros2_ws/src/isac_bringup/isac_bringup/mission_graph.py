"""The mission graph brought up, flown and stopped in order: :class:`Mission` starts the nodes,
waits for their discovery, refuses a graph beside another one, follows planning and flight, and
stops the graph with the recorder last (inputs: mission_inputs.py; outputs: mission_outputs.py)."""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path
from typing import Any, Optional

from isac_common import topics

from .mission_inputs import MissionInputs
from .mission_outputs import MissionOutputs
from .mission_params import MissionError
from .mission_processes import EXECUTABLES, NODES, Child, Watcher, graph_conflicts, install_prefix, node_name


class Mission(MissionInputs, MissionOutputs):
    """One mission: ``prepare`` (MissionInputs), ``run``, ``finish`` / ``conclude`` (MissionOutputs)."""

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
