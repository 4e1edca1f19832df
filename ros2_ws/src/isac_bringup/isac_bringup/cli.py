"""`isac` subcommands. Each lives in its own module with a ``main(argv) -> int``; this file
only dispatches, so `isac --help` works before any heavy import."""
from __future__ import annotations

import importlib
import sys

from isac_common.cliargs import RUNTIME_ERROR, USAGE_ERROR, fail

# name -> (module, one-line help)
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    'mission': ('isac_bringup.mission', 'plan, fly and record a mission; write metrics and figures'),
    'live': ('isac_bringup.live', 'serve a running graph to Foxglove over WebSocket (live view)'),
    'beamform': ('isac_beamformer.cli', 'solve the beamforming of one slot at one position'),
    'analyze': ('isac_analysis.analyze', 'metrics.json and figures from a recorded mission bag'),
    'figures': ('isac_analysis.figures', 'redraw a mission\'s figures from its CSVs alone (--style paper)'),
    'sweep': ('isac_tools.sweep', 'average rate vs sensing threshold over schemes (paper Fig. 9)'),
    'study': ('isac_tools.study', 'Monte-Carlo over disturbance seeds: schemes x beam modes, table + figures'),
    'compare': ('isac_analysis.compare', 'paper Figs. 5, 6, 8 from several mission runs'),
    'layout': ('isac_tools.foxglove_layout', 'write the Foxglove layout (plots on receive time: bags and live)'),
    'table': ('isac_analysis.results_table', 'markdown results table (mean and spread) from runs\' metrics.json'),
    'topic': ('isac_tools.ros2cli.topic', 'list, echo, hz, info topics, pub messages (as ros2 topic)'),
    'service': ('isac_tools.ros2cli.service', 'list services, call one with a YAML request (as ros2 service)'),
    'node': ('isac_tools.ros2cli.node', 'list nodes, show their endpoints (as ros2 node)'),
    'param': ('isac_tools.ros2cli.param', 'get, set, list, dump node parameters (as ros2 param)'),
    'bag': ('isac_tools.ros2cli.bag', 'info, play and record of rosbag2 bags (as ros2 bag)'),
    'interface': ('isac_tools.ros2cli.interface', 'list interface types, show a definition (as ros2 interface)'),
}

USAGE = """usage: isac <subcommand> [options]

Runs inside the workspace environment (venv + ros2_ws/install), bootstrapping it if needed.

subcommands:
  run PKG EXE [--ros-args ...]   run one node, as `ros2 run` would
  exec CMD [ARGS...]             run any command in the workspace environment
{table}

`isac <subcommand> --help` shows the options of each, with their defaults.
Errors are one line `isac <subcommand>: error: ...`; exit codes: 0 success,
2 bad input (options, paths, files), 1 a run that failed. Users and targets are
numbered from 0 everywhere.
"""


def _usage() -> str:
    width = max(len(n) for n in SUBCOMMANDS) + 2
    table = '\n'.join(f'  {n:<{width + 21}}{h}' for n, (_, h) in SUBCOMMANDS.items())
    return USAGE.format(table=table)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ('-h', '--help', 'help'):
        print(_usage(), file=sys.stdout if argv else sys.stderr)
        return 0 if argv else USAGE_ERROR
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        return fail('isac', f'unknown subcommand {name!r} (see isac --help)', USAGE_ERROR)
    module_name = SUBCOMMANDS[name][0]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            return fail(f'isac {name}', f'not available in this build ({module_name} is not installed)',
                        RUNTIME_ERROR)
        raise
    return int(module.main(rest) or 0)


if __name__ == '__main__':
    sys.exit(main())
