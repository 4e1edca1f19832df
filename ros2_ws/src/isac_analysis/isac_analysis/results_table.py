"""`isac table RUN [RUN ...] [--out FILE]`: the results table (markdown) from the runs'
metrics.json, so the numbers quoted in docs are regenerated, never typed.

RUN is a mission output directory (holding metrics.json), a metrics.json file, or a bag
(the metrics.json next to it). Runs
of the same configuration (scenario, scheme, beam mode, Theta_th, disturbance profile
from params) are one row: the mean, and with several runs the spread as ``min-max`` and
their count ``n``. Every column's definition is the metrics field it is computed from
(docs/METRICS.md); the footer names the commits and the command that wrote the table.
"""
from __future__ import annotations

import datetime
import json
import shlex
import sys
from pathlib import Path
from typing import Any, Callable, Optional

import numpy as np

from isac_common.cliargs import RUNTIME_ERROR, USAGE_ERROR, ArgumentParser, fail

# column header -> (metrics value of one run, format)
Getter = Callable[[dict], Optional[float]]


def _get(*path: str) -> Getter:
    def f(m: dict) -> Optional[float]:
        v: Any = m
        for p in path:
            v = v.get(p) if isinstance(v, dict) else None
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None
    return f


COLUMNS: list[tuple[str, Getter, str]] = [
    ('planned R_ave [bits/s/Hz]', _get('planned_avg_rate'), '.2f'),
    ('actual R_ave [bits/s/Hz]', _get('actual_avg_rate'), '.2f'),
    ('tracking RMS [m]', _get('tracking_rms_error_m'), '.3g'),
    ('tracking max [m]', _get('tracking_max_error_m'), '.3g'),
    ('below Θth in flight [s]', _get('time_below_threshold_s'), '.2f'),
    ('of it in the plan [s]', _get('violation_split', 'in_plan_s'), '.2f'),
    ('min margin planned [dB]', _get('planned_min_margin_db'), '+.2f'),
    ('min margin actual [dB]', _get('min_gain_margin_db'), '+.2f'),
    ('max speed [m/s]', _get('max_speed_mps'), '.1f'),
    ('planning wall [s]', _get('planning_wall_time_s'), '.1f'),
    ('outer iterations', _get('provenance', 'planner', 'outer_iterations'), '.0f'),
]


def _metrics_file(run: Path) -> Path:
    """metrics.json of a run: the file itself, a mission folder's, or the one next to a bag."""
    run = Path(run)
    if run.is_file() and run.suffix == '.json':
        return run
    if run.is_dir() and (run / 'metrics.json').is_file():
        return run / 'metrics.json'
    from .bag_io import bag_directory
    return bag_directory(run).parent / 'metrics.json'


def collect(runs: list[Path]) -> list[dict]:
    """The metrics of every run that has a metrics.json (others are skipped)."""
    out = []
    for r in runs:
        f = _metrics_file(Path(r))
        if f.is_file():
            m = json.loads(f.read_text())
            m['_run'] = str(r)
            out.append(m)
    return out


def _key(m: dict) -> tuple:
    prov = m.get('provenance') or {}
    th = m.get('theta_th_dbm')
    return (m.get('scenario'), m.get('scheme'), prov.get('beam_mode'),
            round(th, 2) if isinstance(th, (int, float)) else str(th))


def _cell(values: list[Optional[float]], fmt: str) -> str:
    v = np.array([x for x in values if x is not None], float)
    if not v.size:
        return 'n/a'
    if v.size == 1 or np.ptp(v) == 0:
        return format(float(v[0]), fmt)
    return f'{format(float(v.mean()), fmt)} ({format(float(v.min()), fmt)} to {format(float(v.max()), fmt)})'


def render(metrics: list[dict], command: Optional[str] = None, title: Optional[str] = None) -> str:
    """The markdown table of ``metrics`` (one row per configuration), under ``# title`` if given."""
    groups: dict[tuple, list[dict]] = {}
    for m in metrics:
        groups.setdefault(_key(m), []).append(m)
    head = ['scenario', 'scheme', 'beams', 'Θth [dBm]', 'n'] + [c[0] for c in COLUMNS]
    lines = [f'# {title}', ''] if title else []
    lines += ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for (scenario, scheme, beams, th), ms in sorted(groups.items(), key=lambda kv: tuple(map(str, kv[0]))):
        th_s = format(th, '.1f') if isinstance(th, float) else str(th)
        cells = [str(scenario), str(scheme), str(beams or 'planned'), th_s, str(len(ms))]
        cells += [_cell([g(m) for m in ms], fmt) for _, g, fmt in COLUMNS]
        lines.append('| ' + ' | '.join(cells) + ' |')
    # the code that flew (older metrics.json: the analysing commit, which was the flying one)
    prov = [m.get('provenance') or {} for m in metrics]
    commits = sorted({p.get('flown_commit') or p.get('analysed_commit') or p.get('git_commit') or 'unknown'
                      for p in prov})
    dirty = any(p.get('flown_dirty') or p.get('git_dirty') for p in prov)
    when = datetime.datetime.now(datetime.timezone.utc).strftime('%Y-%m-%d %H:%M UTC')
    lines += ['', f'{len(metrics)} runs; commit(s) {", ".join(c[:12] for c in commits)}'
              + (' (with uncommitted changes)' if dirty else '') + f'; written {when}'
              + (f' by `{command}`' if command else '') + '.',
              'Several runs of one configuration: mean (min to max). Column definitions: the metrics.json '
              'fields of docs/METRICS.md (planned R_ave = `planned_avg_rate`, below Θth = '
              '`time_below_threshold_s`, of it in the plan = `violation_split.in_plan_s`, ...).', '']
    return '\n'.join(lines)


def main(argv: Optional[list[str]] = None) -> int:
    ap = ArgumentParser(prog='isac table', description=__doc__.split('\n\n')[0] + (
        '\nExit codes: 0 written, 2 bad input (a RUN without metrics.json), 1 output not written.'))
    ap.add_argument('runs', nargs='+', type=Path, metavar='RUN', help='mission output directories or metrics.json files')
    ap.add_argument('--out', type=Path, default=None, help='markdown file to write (default: print to stdout)')
    ap.add_argument('--title', default='Results', help='heading above the table')
    args = ap.parse_args(argv)
    missing = [str(r) for r in args.runs if not _metrics_file(r).is_file()]
    if missing:
        return fail('isac table', f'no metrics.json in {", ".join(missing)} (run isac analyze first)', USAGE_ERROR)
    try:
        metrics = collect(args.runs)
    except (OSError, json.JSONDecodeError) as exc:
        return fail('isac table', f'cannot read metrics: {exc}', USAGE_ERROR)
    text = render(metrics, command='isac table ' + ' '.join(shlex.quote(a) for a in (argv or sys.argv[1:])),
                  title=args.title)
    if args.out is None:
        print(text)
        return 0
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
    except OSError as exc:
        return fail('isac table', str(exc), RUNTIME_ERROR)
    print(f'wrote {args.out} ({len(metrics)} runs)')
    return 0


if __name__ == '__main__':
    sys.exit(main())
