"""``isac layout OUT``: the Foxglove layout of a mission (docs/foxglove/isac-mission.json), from one
definition in this module.

The file is in the format the Foxglove app exports and imports ("Layouts > Import from file":
``configById`` + the panel tree ``layout``). foxglove-sdk 0.30's ``foxglove.layouts`` builds a
different document (``version``/``content``, documented for its notebook widget), so the one
definition here is written out in the app's format directly.

Time base: every plot orders its points by ``receiveTime``: in a bag that is the log time (the
recorder's receive time, wall clock), in a live connection the arrival time; both exist in both.
The messages' header stamps are sim time (1 s at plan time 0), which lands decades away from a
bag's wall-clock timeline, so no series uses ``headerStamp``. The topics are the product's ROS
topics (isac_common.topics) under the same names in a bag and in a live view, qualified in the
graph's namespace (``--namespace uav1``: ``/uav1/uav/odometry``; default ``/``, the shipped copy).
No rclpy import.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from isac_common import topics
from isac_common.cliargs import RUNTIME_ERROR, USAGE_ERROR, ArgumentParser, fail


TIMESTAMP_METHOD = 'receiveTime'
DEFAULT_OUT = Path('docs/foxglove/isac-mission.json')


@dataclass(frozen=True)
class Series:
    path: str          # Foxglove message path: topic, then fields, [i] indexes, .@norm
    label: str


@dataclass(frozen=True)
class Plot:
    key: str           # panel id suffix (``Plot!<key>``)
    title: str
    series: tuple[Series, ...]


def _qualify(namespace: str):
    """name -> its fully qualified name in ``namespace`` (the layout names what the bag records)."""
    return lambda name: topics.qualified(name, namespace)


def _num_users() -> int:
    from isac_common.scenario import load_scenario
    return load_scenario('paper').num_users    # the shipped scenarios (paper, quick) share the users


def plots(namespace: str = topics.ROOT) -> tuple[Plot, ...]:
    """The plots of the layout: sensing margin, user rates, speed, planning progress."""
    _q = _qualify(namespace)
    users = tuple(Series(f'{_q(topics.COMM_RATES)}.user_rates[{m}]', f'R_{m}') for m in range(_num_users()))
    return (
        Plot('isacmargin', 'sensing margin min_j 10 log10(gain / threshold) [dB] (below 0: violated)',
             (Series(f'{_q(topics.BEAM_PATTERN_GAIN)}.min_margin_db', 'min gain margin [dB]'),)),
        Plot('isacrates', 'user rates R_m and weighted sum rate [bits/s/Hz]',
             users + (Series(f'{_q(topics.COMM_RATES)}.weighted_sum_rate', 'sum_m rho_m R_m'),)),
        Plot('isacspeed', 'vehicle speed |v| [m/s]',
             (Series(f'{_q(topics.ODOMETRY)}.twist.twist.linear.@norm', '|v| [m/s]'),)),
        Plot('isacplanner', 'planning: R_ave of the current iterate [bits/s/Hz]',
             (Series(f'{_q(topics.PLANNER_STATUS)}.avg_rate', 'R_ave'),)),
    )


def _plot_config(p: Plot) -> dict[str, Any]:
    return {'title': p.title,
            'paths': [{'value': s.path, 'enabled': True, 'timestampMethod': TIMESTAMP_METHOD, 'label': s.label}
                      for s in p.series],
            'showLegend': True, 'legendDisplay': 'floating', 'showXAxisLabels': True, 'showYAxisLabels': True,
            'isSynced': True}


def _scene(namespace: str) -> dict[str, Any]:
    """3D panel: the scene (isac/markers), the vehicle (odometry arrow), the planned path; frame map."""
    _q = _qualify(namespace)
    return {
        'followTf': 'map', 'followMode': 'follow-none',
        'scene': {'enableStats': False, 'backgroundColor': '#20232a'},
        'cameraState': {'distance': 650, 'perspective': True, 'phi': 50, 'thetaOffset': 0,
                        'targetOffset': [500, 450, 0], 'target': [0, 0, 0], 'targetOrientation': [0, 0, 0, 1],
                        'fovy': 45, 'near': 0.5, 'far': 5000},
        'layers': {'grid': {'layerId': 'foxglove.Grid', 'visible': True, 'frameId': 'map', 'size': 1000,
                            'divisions': 20, 'position': [500, 450, -1], 'color': '#ffffff30'}},
        'topics': {_q(topics.MARKERS): {'visible': True},
                   _q(topics.ODOMETRY): {'visible': True, 'type': 'arrow', 'arrowScale': [20, 3, 3],
                                     'color': '#ff5050ff'},
                   _q(topics.PLAN_PATH): {'visible': True, 'lineWidth': 1.5, 'gradient': ['#3080ffff', '#3080ffff']}},
    }


def _column(ids: list[str]) -> Any:
    """A column of panels of equal height (a mosaic tree of nested splits)."""
    if len(ids) == 1:
        return ids[0]
    return {'direction': 'column', 'first': ids[0], 'second': _column(ids[1:]),
            'splitPercentage': round(100 / len(ids), 1)}


def layout(namespace: str = topics.ROOT) -> dict[str, Any]:
    """The layout JSON (Foxglove app format) of the graph in ``namespace``."""
    _q = _qualify(namespace)
    config: dict[str, Any] = {'3D!isacscene': _scene(namespace)}
    for p in plots(namespace):
        config[f'Plot!{p.key}'] = _plot_config(p)
    config['StateTransitions!isacphase'] = {
        'paths': [{'value': f'{_q(topics.PLANNER_STATUS)}.phase', 'timestampMethod': TIMESTAMP_METHOD}], 'isSynced': True}
    config['RawMessages!isacstatus'] = {'topicPath': _q(topics.PLANNER_STATUS), 'diffEnabled': False,
                                        'diffMethod': 'custom', 'diffTopicPath': '', 'showFullMessageForDiff': False,
                                        'expansion': 'all'}
    right = [k for k in config if k.startswith('Plot!')] + ['StateTransitions!isacphase', 'RawMessages!isacstatus']
    return {'configById': config, 'globalVariables': {}, 'userNodes': {}, 'playbackConfig': {'speed': 1},
            'layout': {'direction': 'row', 'first': '3D!isacscene', 'second': _column(right),
                       'splitPercentage': 55}}


def render(namespace: str = topics.ROOT) -> str:
    return json.dumps(layout(namespace), indent=2) + '\n'


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog='isac layout', description=(
        'write the Foxglove layout of a mission (3D scene, sensing margin, user rates, speed, planner) as JSON '
        '(Foxglove: Layouts > Import from file); the shipped copy is docs/foxglove/isac-mission.json'))
    ap.add_argument('out', type=Path, help='output file (a directory: OUT/isac-mission.json)')
    ap.add_argument('--namespace', default=topics.ROOT, metavar='NS',
                    help="the graph's ROS namespace, as given to `isac mission --namespace` (default '/')")
    args = ap.parse_args(argv)
    why = topics.namespace_error(args.namespace)
    if why:
        return fail('isac layout', f'--namespace {args.namespace!r} is not a ROS namespace: {why}', USAGE_ERROR)
    out = args.out / DEFAULT_OUT.name if args.out.is_dir() else args.out
    if not out.parent.is_dir():
        return fail('isac layout', f'directory {out.parent} does not exist', USAGE_ERROR)
    try:
        out.write_text(render(args.namespace))
    except OSError as exc:
        return fail('isac layout', str(exc), RUNTIME_ERROR)
    print(f'wrote {out}')
    return 0
