"""`isac mission`: plan, fly and record one mission as real ROS 2 processes (the launch
replacement), then analyse the bag.

Processes (own names, own logs in OUT/logs/): recorder, isac_beamformer, sensing_monitor, visualizer,
isac_world, plant, planner. The entry script waits until all are discovered, shows progress (planner
phase / iteration / R_ave; flight sim time / horizon), waits for `/uav/flight_status`
complete, stops the graph in order (recorder last, so the bag holds everything), then
writes OUT/metrics.json and OUT/figures/ and judges the flight against its bounds
(isac_analysis.verdict): "done" (exit 0), or "completed with violations: ..." (exit 3).
If any process dies, or on SIGINT/SIGTERM, the others are stopped, the bag is closed, and the exit code is non-zero; OUT/FAILED then says
why (a complete run has OUT/metrics.json and no FAILED).
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
from typing import Any, Optional

from isac_common import topics
from isac_common.cliargs import ArgumentParser, checked

from isac_planner import schemes

from .lifeline import PARENT_PID_ENV, ParentWatch, expected_parent
from .mission_graph import Mission
from .mission_params import MissionError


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
    from isac_analysis.figstyle import add_formats_argument, add_no_figures_argument
    add_formats_argument(ap, "the analysis's figure formats")
    add_no_figures_argument(ap)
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
