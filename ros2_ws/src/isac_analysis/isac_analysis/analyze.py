"""``isac analyze BAG [--out DIR] [--force] [--figure-formats LIST]``: metrics.json and figures
from a recorded mission bag.

The bag is read with rosbags' AnyReader using only the message definitions stored in it,
so bags from other machines or versions open without this project's types. DIR defaults
to the bag's parent directory (``isac mission --out DIR`` records ``DIR/bag``). Writes
``DIR/figures/*.csv`` (every plotted series), the figures drawn from those CSVs alone
(``DIR/figures/*.png|pdf|svg``, or only the formats of ``--figure-formats``, and ``flight.gif``;
``isac figures DIR`` redraws them), then
``DIR/metrics.json`` (last, atomically: a metrics.json exists only for a finished analysis). A bag left unclosed by a killed recorder is analysed from
its flushed part (repaired into a temporary copy; the original is not modified).

Exit codes: 0 done (possibly with ``warnings`` in metrics.json and nulls for what the bag
lacks; a flight that missed its bounds too: ``verdict`` in metrics.json and the headline say
so, the exit code of the analysis does not), 2 bad input (missing path, not a bag, unreadable bag, no mission topics, an
existing metrics.json without ``--force``), 1 the output could not be written.
Metric definitions and the time convention: :mod:`isac_analysis.metrics`.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from isac_common import topics
from isac_common.cliargs import RUNTIME_ERROR, USAGE_ERROR, ArgumentParser, fail, output_dir_error

from .bag_io import BagError, bag_directory, bag_metadata, check_bag, open_reader, repair, storage_file
from .metrics import MissionData, Series, compute, units_map

# table names (isac_common.topics), qualified in the bag's namespace when read
MISSION_INPUTS = (topics.SCENARIO, topics.PLAN_WAYPOINTS, topics.PLAN_BEAMFORMING, topics.ODOMETRY,
                  topics.COMM_RATES, topics.BEAM_PATTERN_GAIN, topics.FLIGHT_STATUS,
                  topics.PLANNER_STATUS, topics.WORLD_USERS, topics.USER_REPORTS, topics.BEAMFORMING,
                  topics.SENSING_TASKS)


class AnalysisError(Exception):
    """Bad input; the message is the one line shown to the user."""


def _s(stamp: Any) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def _xyz(p: Any) -> list[float]:
    return [float(p.x), float(p.y), float(p.z)]


def _stack(rows: list[Any], width: int | None = None) -> np.ndarray:
    """2-D array of equal-length rows; ragged rows (a malformed message) padded with NaN."""
    n = width if width is not None else max((len(r) for r in rows), default=0)
    out = np.full((len(rows), n), np.nan)
    for i, r in enumerate(rows):
        r = np.asarray(r, float)[:n]
        out[i, :len(r)] = r
    return out


def namespace_of(bag: Path) -> str:
    """The namespace of the bag's topics (its provenance record); AnalysisError if it names none."""
    from .provenance import bag_namespace
    try:
        return bag_namespace(bag)
    except ValueError as exc:
        raise AnalysisError(str(exc)) from None


def load_mission(bag: Path, namespace: str | None = None) -> MissionData:
    """Read the mission topics of ``bag`` into arrays (raises BagError/AnalysisError); their names
    qualified in ``namespace`` (default: the one the bag's provenance names, '/' for none)."""
    ns = namespace_of(bag) if namespace is None else namespace
    inputs = {topics.qualified(name, ns): name for name in MISSION_INPUTS}
    reader = open_reader(bag)
    data = MissionData()
    try:
        conns = [c for c in reader.connections if c.topic in inputs]
        data.counts = {c.topic: c.msgcount for c in reader.connections}
        if not conns:
            raise AnalysisError(f'bag {bag} has none of the mission topics ({", ".join(inputs)})')
        odo: dict[str, list] = {'stamp': [], 'recv': [], 'pos': [], 'vel': []}
        rat: dict[str, list] = {'stamp': [], 'recv': [], 'wsr': [], 'ur': []}
        gai: dict[str, list] = {'stamp': [], 'recv': [], 'g': [], 'th': []}
        world: list[tuple] = []   # isac/world/users: (stamp, ids, present, positions, velocities)
        reports: list[tuple] = []  # isac/users: (receipt, report stamp, user, present, x, y)
        for conn, t_ns, raw in reader.messages(connections=conns):
            try:
                msg = reader.deserialize(raw, conn.msgtype)
            except Exception as exc:  # noqa: BLE001 - one bad message must not end the analysis
                data.warnings.append(f'{conn.topic}: undecodable message skipped ({exc})')
                continue
            topic, recv = inputs[conn.topic], t_ns * 1e-9   # the table's name
            if topic == topics.SCENARIO:
                data.scenario = {
                    'name': msg.name, 'altitude': float(msg.altitude), 'v_max': float(msg.v_max),
                    'users': np.array([_xyz(p) for p in msg.users]).reshape(-1, 3),
                    'user_weights': np.asarray(msg.user_weights, float),
                    'targets': np.array([_xyz(p) for p in msg.targets]).reshape(-1, 3),
                    'gain_thresholds_w': np.asarray(msg.gain_thresholds_w, float),
                    'start': _xyz(msg.start), 'goal': _xyz(msg.goal),
                    'horizon_s': float(msg.horizon_s), 'num_slots': int(msg.num_slots),
                    'num_antennas': int(msg.num_antennas), 'p_max_w': float(msg.p_max_w),
                    'beta0': float(msg.beta0), 'noise_power_w': float(msg.noise_power_w),
                    'path_loss_exponent': float(msg.path_loss_exponent)}
            elif topic == topics.PLAN_WAYPOINTS and getattr(msg, 'revision', 0) == 0:   # the nominal plan
                data.waypoints = {'scheme': msg.scheme, 't': np.asarray(msg.t, float),
                                  'position': np.array([_xyz(p) for p in msg.position]).reshape(-1, 3)}
            elif topic == topics.PLAN_BEAMFORMING and getattr(msg, 'revision', 0) == 0:
                slots = list(msg.slots)
                data.schedule = {
                    'scheme': msg.scheme,
                    'start': np.array([s.slot_start_s for s in slots], float),
                    'end': np.array([s.slot_end_s for s in slots], float),
                    'wsr': np.array([s.weighted_sum_rate for s in slots], float),
                    'user_rates': _stack([s.user_rates for s in slots]),
                    'target_gains': _stack([s.target_gains_w for s in slots]),
                    'position': np.array([_xyz(s.uav_position) for s in slots]).reshape(-1, 3),
                    'w': [(np.asarray(s.w_real) + 1j * np.asarray(s.w_imag)).reshape(s.num_users, s.num_antennas)
                          for s in slots],
                    'gd': [(np.asarray(s.gd_real) + 1j * np.asarray(s.gd_imag)).reshape(s.num_antennas, s.num_antennas)
                           for s in slots]}
            elif topic == topics.ODOMETRY:
                odo['stamp'].append(_s(msg.header.stamp))
                odo['recv'].append(recv)
                odo['pos'].append(_xyz(msg.pose.pose.position))
                odo['vel'].append(_xyz(msg.twist.twist.linear))
            elif topic == topics.COMM_RATES:
                rat['stamp'].append(_s(msg.header.stamp))
                rat['recv'].append(recv)
                rat['wsr'].append(float(msg.weighted_sum_rate))
                rat['ur'].append(np.asarray(msg.user_rates, float))
            elif topic == topics.BEAM_PATTERN_GAIN:
                gai['stamp'].append(_s(msg.header.stamp))
                gai['recv'].append(recv)
                gai['g'].append(np.asarray(msg.gains_w, float))
                gai['th'].append(np.asarray(msg.thresholds_w, float))
            elif topic == topics.WORLD_USERS:
                world.append((_s(msg.header.stamp), [int(i) for i in msg.user_ids], [bool(b) for b in msg.present],
                              [_xyz(p)[:2] for p in msg.positions], [_xyz(v)[:2] for v in msg.velocities]))
            elif topic == topics.USER_REPORTS:   # the users' reports as the UAV received them (figures)
                rx = _s(msg.header.stamp)
                for r in msg.reports:
                    p = _xyz(r.position)
                    if all(np.isfinite(p[:2])):
                        reports.append((rx, _s(r.report_stamp), int(r.user_id), bool(r.present), p[0], p[1]))
            elif topic == topics.FLIGHT_STATUS:
                data.flight_status.append({
                    'stamp_s': _s(msg.header.stamp), 'recv_s': recv, 'state': msg.state, 't': float(msg.t),
                    'horizon_s': float(msg.horizon_s),
                    'final_position_error_m': float(msg.final_position_error_m), 'message': msg.message,
                    'saturation_time_s': float(msg.saturation_time_s),
                    'rotor_saturation_time_s': [float(v) for v in msg.rotor_saturation_time_s],
                    'adopted_revisions': [int(v) for v in getattr(msg, 'adopted_revisions', [])],
                    'revisions_refused': int(getattr(msg, 'revisions_refused', 0))})
            elif topic == topics.BEAMFORMING:     # the beams in force, one message per slot (the last kept)
                try:
                    data.beams_in_force[int(msg.slot)] = (
                        (np.asarray(msg.w_real) + 1j * np.asarray(msg.w_imag)).reshape(msg.num_users, msg.num_antennas),
                        (np.asarray(msg.gd_real) + 1j * np.asarray(msg.gd_imag)).reshape(msg.num_antennas, msg.num_antennas))
                except ValueError as exc:
                    data.warnings.append(f'{conn.topic}: beams of slot {int(msg.slot)} skipped ({exc})')
            elif topic == topics.SENSING_TASKS:
                data.sensing_tasks.append({'stamp_s': _s(msg.header.stamp), 'tasks': [
                    {'task_id': int(k.task_id), 'points': np.array([[p.x, p.y] for p in k.points], float).reshape(-1, 2),
                     'threshold_w': float(k.gain_threshold_w), 'start_s': float(k.start_s), 'end_s': float(k.end_s),
                     'request_s': float(k.request_s), 'description': str(k.description)} for k in msg.tasks]})
            elif topic == topics.PLANNER_STATUS:
                data.planner_status.append({'scheme': msg.scheme, 'phase': msg.phase,
                                            'stamp_s': _s(msg.header.stamp),
                                            'elapsed_s': float(msg.elapsed_s), 'avg_rate': float(msg.avg_rate),
                                            'outer_iteration': int(msg.outer_iteration),
                                            'converged': bool(msg.converged), 'message': str(msg.message),
                                            'max_constraint_violation': float(msg.max_constraint_violation),
                                            'replan_outcome': str(getattr(msg, 'replan_outcome', '')),
                                            'replan_first_slot': int(getattr(msg, 'replan_first_slot', 0)),
                                            'replan_latency_s': float(getattr(msg, 'replan_latency_s', 0.0))})
    finally:
        reader.close()
    if world:
        data.world_users = _world_users(world, data)
    if reports:
        cols = np.array(reports, float).reshape(-1, 6)
        data.user_reports = {'receipt': cols[:, 0], 'stamp': cols[:, 1], 'user': cols[:, 2].astype(int),
                             'present': cols[:, 3].astype(bool), 'positions': cols[:, 4:6]}
    if odo['stamp']:
        data.odometry = Series(np.array(odo['stamp']), np.array(odo['recv']),
                               {'position': np.array(odo['pos']), 'velocity': np.array(odo['vel'])})
    if rat['stamp']:
        data.rates = Series(np.array(rat['stamp']), np.array(rat['recv']),
                            {'wsr': np.array(rat['wsr']), 'user_rates': _stack(rat['ur'])})
    if gai['stamp']:
        widths = {len(g) for g in gai['g']}
        if len(widths) > 1:
            data.warnings.append(f'beam_pattern_gain messages have {sorted(widths)} targets; using the first '
                                 f'{min(widths)}')
        n = min(widths)
        data.gains = Series(np.array(gai['stamp']), np.array(gai['recv']),
                            {'gains': _stack(gai['g'], n), 'thresholds': _stack(gai['th'], n)})
        if data.scenario is not None and np.isnan(data.gains.values['thresholds']).any():
            # thresholds missing from the messages: take the scenario's
            th = data.scenario['gain_thresholds_w'][:n]
            if len(th) == n:
                data.gains.values['thresholds'] = np.broadcast_to(th, (len(gai['stamp']), n)).copy()
    return data


def _world_users(samples: list[tuple], data: MissionData) -> dict[str, np.ndarray] | None:
    """The recorded ground truth as arrays (MissionData.world_users): messages in stamp order,
    each user carried forward from its last sample where a message omits it (the scenario's
    position, present, at rest before its first).  None (and a warning) if a message does not fit."""
    M = len(data.scenario['users']) if data.scenario is not None else 1 + max(max(s[1], default=0) for s in samples)
    samples = sorted(samples, key=lambda s: s[0])
    users0 = (np.asarray(data.scenario['users'], float)[:, :2] if data.scenario is not None else np.zeros((M, 2)))
    stamp, present = np.full(M, samples[0][0]), np.ones(M, bool)
    pos, vel = users0.copy(), np.zeros((M, 2))
    rows: dict[str, list] = {'stamp': [], 'present': [], 'positions': [], 'velocities': []}
    for t, ids, pr, xy, v in samples:
        if not (len(ids) == len(pr) == len(xy) == len(v)) or any(not 0 <= i < M for i in ids) \
                or not np.all(np.isfinite(np.asarray(xy + v, float).reshape(-1))):
            data.warnings.append(f'isac/world/users message at {t:.3f} s does not fit the scenario\'s {M} users: '
                                 'ground truth ignored')
            return None
        for i, p_, x, u in zip(ids, pr, xy, v):
            stamp[i], present[i], pos[i], vel[i] = t, p_, x, u
        for k, a in (('stamp', stamp), ('present', present), ('positions', pos), ('velocities', vel)):
            rows[k].append(a.copy())
    return {k: np.array(v) for k, v in rows.items()}


def analyze(bag: Path, out: Path, force: bool = False,
            figure_formats: tuple[str, ...] | None = None, figures: bool = True) -> dict[str, Any]:
    """Metrics and figures of ``bag`` into ``out``; returns the metrics. Refuses to replace
    an existing ``out/metrics.json`` unless ``force``. ``figure_formats``: the figures' file
    formats (default all of ``figstyle.FORMATS``; PNG always among them). ``figures`` False: the
    figures' CSV data only (``isac figures OUT`` draws them from it later; drawing is ~70 % of an
    analysis' CPU)."""
    bag = Path(bag)
    if not bag.exists():
        raise AnalysisError(f'bag {bag} does not exist')
    bag = bag_directory(bag)
    if (out / 'metrics.json').exists() and not force:
        raise AnalysisError(f'{out / "metrics.json"} exists already; use --force to replace it '
                            f'or --out for another directory')
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix='isac-analyze-') as tmp:
        try:
            check_bag(bag)
            source = bag
        except BagError as exc:
            if not bag.is_dir() or (bag / 'metadata.yaml').exists() or storage_file(bag) is None:
                raise AnalysisError(str(exc)) from None
            source, _counts = repair(bag, Path(tmp) / 'repaired')
            notes.append(f'bag {bag} was not closed (recorder killed?): analysed its flushed part '
                         f'(repaired copy; original untouched)')
        namespace = namespace_of(source)
        data = load_mission(source, namespace)
        in_force = data.beams_in_force   # the beams flown (isac/beamforming), for the beam map, the animation
        from .provenance import RECORD
        flown = bag_metadata(source, RECORD)     # the provenance the bag carries (None: older bags)
    data.warnings[:0] = notes
    metrics = compute(data)
    metrics['bag'] = str(bag.resolve())
    add_provenance(metrics, bag, flown)
    add_verdict(metrics, bag)
    # every plotted series to CSV first, then the figures from those CSVs alone (as `isac figures`)
    from .figure_data import write_figure_data
    data_files = write_figure_data(data, metrics, in_force, out / 'figures')
    drawn: list[Path] = []
    if figures:
        from .plots import make_figures  # matplotlib only once the input is known to be good
        from .figstyle import FORMATS
        drawn = make_figures(out / 'figures', warnings=metrics['warnings'],
                             formats=FORMATS if figure_formats is None else figure_formats)
    metrics['figures'] = [str(p.relative_to(out)) for p in drawn if p.suffix == '.png']
    metrics['data_files'] = sorted(str(p.relative_to(out)) for p in data_files)
    metrics['units'] = units_map()
    _write_json_atomic(out / 'metrics.json', metrics)
    return metrics


def add_provenance(metrics: dict[str, Any], bag: Path, flown: dict[str, str] | None = None) -> None:
    """The commits of the flying code (the bag's provenance record ``flown``) and of the analysing
    code, with a warning when they differ; params digest, seed and beam mode (from the run's
    params.yaml next to the bag, as ``isac mission`` writes it) into ``metrics['provenance']``."""
    import datetime
    import hashlib
    from . import provenance
    prov = metrics.setdefault('provenance', {})
    commits, differs = provenance.compare(flown, *provenance.code_state())
    prov.update(commits)
    prov['recorded'] = dict(flown or {})
    if differs:   # (a bag without a record, from before records: flown_commit and code_differs null)
        metrics['warnings'].append(differs)
    params_file = Path(bag).resolve().parent / 'params.yaml'
    prov.update({'params_file': None, 'params_sha256': None, 'seed': None, 'beam_mode': None})
    if params_file.is_file():
        from isac_common.errors import InputError
        from isac_common.files import read_mapping
        raw = params_file.read_bytes()
        prov['params_file'] = str(params_file)
        prov['params_sha256'] = hashlib.sha256(raw).hexdigest()
        try:   # the project's one defensive reader: any defect is one warning line
            params = read_mapping(params_file, allow_empty=True, what='params file')

            def node(name: str) -> dict:
                body = params.get(name)
                body = body.get('ros__parameters') if isinstance(body, dict) else None
                return body if isinstance(body, dict) else {}
            prov['seed'] = node('plant').get('seed')
            prov['beam_mode'] = node('isac_beamformer').get('beam_mode')
        except InputError as exc:
            metrics['warnings'].append(f'not readable params: {exc}')
    else:
        metrics['warnings'].append(f'no params.yaml next to the bag ({params_file}): seed, beam mode and '
                                   'params digest unknown')
    prov['analysed_at_utc'] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')


def add_verdict(metrics: dict[str, Any], bag: Path) -> None:
    """``metrics['verdict']``: the flight judged against the bounds of the run's params.yaml
    next to the bag (``isac_mission`` section), else against the defaults (with a warning)."""
    from .verdict import bounds_of_run, judge
    bounds, note = bounds_of_run(Path(bag).resolve().parent / 'params.yaml')
    if note:
        metrics['warnings'].append(note)
    metrics['verdict'] = judge(metrics, bounds)


def _write_json_atomic(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix('.json.tmp')
    tmp.write_text(json.dumps(obj, indent=2, default=_json_default) + '\n')
    os.replace(tmp, path)


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f'not JSON serialisable: {type(o).__name__}')


def _headline(m: dict[str, Any]) -> Iterable[str]:
    def f(x: Any, fmt: str = '.3f') -> str:
        return 'n/a' if x is None else format(x, fmt)
    th = m['theta_th_dbm']
    yield (f"scheme {m['scheme'] or 'n/a'}  beams {m['provenance'].get('beam_mode') or 'n/a'}  "
           f"Theta_th {'per target' if isinstance(th, list) else f(th, '.1f') + ' dBm'}  "
           f"horizon {f(m['horizon_s'], '.1f')} s")
    yield (f"R_ave [bits/s/Hz]: planned {f(m['planned_avg_rate'])}  actual {f(m['actual_avg_rate'])}  "
           f"(planner reported {f(m['planner_avg_rate'])})")
    w = m.get('worst_target') or {}
    yield (f"min gain margin: planned {f(m['planned_min_margin_db'], '+.2f')} dB  actual "
           f"{f(m['min_gain_margin_db'], '+.2f')} dB (target {w.get('index', 'n/a')} at t = "
           f"{f(w.get('time_s'), '.2f')} s)  below threshold {f(m['time_below_threshold_s'], '.2f')} s")
    yield (f"tracking error RMS {f(m['tracking_rms_error_m'])} m  max {f(m['tracking_max_error_m'])} m  "
           f"final position error {f(m['final_position_error_m'])} m  max speed {f(m['max_speed_mps'], '.2f')} m/s")
    p = m['provenance'].get('planner') or {}
    yield (f"planning wall {f(m['planning_wall_time_s'], '.1f')} s ({p.get('outer_iterations', 'n/a')} outer "
           f"iterations, {p.get('phase') or 'n/a'})  flight wall {f(m['flight_wall_time_s'], '.1f')} s")
    if p.get('message'):
        yield f"planner: {p['message']}"   # its warnings (e.g. sensing only at the waypoints) belong here
    from .verdict import describe
    yield f"flight verdict: {describe(m['verdict'])}"


def main(argv: list[str] | None = None) -> int:
    parser = ArgumentParser(prog='isac analyze', description=(
        'metrics.json, figures (paper Figs. 5, 6, 8) and their CSV data from a recorded mission bag\n'
        '(rosbag2 mcap or sqlite3). Exit codes: 0 done, 2 bad input, 1 analysis failed.'))
    parser.add_argument('bag', type=Path,
                        help='bag directory, its .mcap/.db3 file, or a mission output directory (holding bag/)')
    parser.add_argument('--out', type=Path, default=None,
                        help='output directory for metrics.json and figures/ (default: the bag\'s parent)')
    parser.add_argument('--force', action='store_true', help='replace an existing OUT/metrics.json')
    parser.add_argument('--quiet', action='store_true', help='do not print the headline numbers')
    from .figstyle import add_formats_argument, add_no_figures_argument
    add_formats_argument(parser)
    add_no_figures_argument(parser)
    args = parser.parse_args(argv)
    if args.out is not None and output_dir_error(args.out):
        return fail('isac analyze', output_dir_error(args.out), USAGE_ERROR)
    out = args.out if args.out is not None else bag_directory(args.bag).resolve().parent
    try:
        metrics = analyze(args.bag, out, force=args.force, figure_formats=args.figure_formats,
                          figures=not args.no_figures)
    except (AnalysisError, BagError) as exc:
        return fail('isac analyze', str(exc), USAGE_ERROR)
    except OSError as exc:   # output not writable, disk full
        return fail('isac analyze', str(exc), RUNTIME_ERROR)
    if not args.quiet:
        for line in _headline(metrics):
            print(line)
        for w in metrics['warnings']:
            print(f'warning: {w}', file=sys.stderr)
        kinds = ', '.join(f.upper() for f in args.figure_formats)
        if args.no_figures:
            print(f'wrote {out / "metrics.json"} and the figures\' data (CSV) in {out / "figures"}; '
                  f'no figures drawn (isac figures {out} draws them)')
        else:
            print(f'wrote {out / "metrics.json"} and {len(metrics["figures"])} figures ({kinds}; data CSV) '
                  f'in {out / "figures"}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
