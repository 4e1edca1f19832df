"""The data of every mission figure as CSV: written by the analysis, read by the drawing.

``isac analyze`` (and so ``isac mission``) computes every plotted series from the bag and
writes it here (:func:`write_figure_data`); the figures are then drawn from these files
alone (:class:`FigureData`, :mod:`isac_analysis.plots`), so ``isac figures OUT`` redraws
every figure with the bag deleted. No matplotlib here.

Files in ``OUT/figures/`` (one header line naming each column with its unit):

- per figure: ``trajectory_planned.csv``, ``trajectory_actual.csv``, ``sensing_margin.csv``,
  ``sensing_margin_planned.csv``, ``sensing_violations.csv``, ``beam_gain.csv``,
  ``beam_gain_planned.csv``, ``user_rates.csv``, ``user_rates_planned.csv``,
  ``tracking_error.csv``; ``user_rates_true.csv`` (bags with the ground truth isac/world/users:
  rate (11) per user over time at the users' true positions, and their presence), ``user_tracks_true.csv``
  (the recorded truth: t, user, x, y, present) and ``user_tracks_reported.csv`` (isac/users: receipt and
  report time, user, x, y, present; bags with that topic); for the beam map and the animation ``beam_map_targets.csv`` (every
  target's recorded gain and threshold [W]) and ``beam_map_beams.csv`` (the beams in force
  per slot, real and imaginary parts of W and G_d; the ground gain maps are eq. (12) of them).
- shared: ``scene.csv`` (users, targets, start, goal: kind, index, position, weight,
  threshold), ``slots.csv`` (slot boundaries), ``figure_notes.csv`` (key, value: the scalars
  the figures state: scheme, threshold, R_ave, worst target, the scenario's channel).
"""
from __future__ import annotations

import csv
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .metrics import (MissionData, actual_margins, fig8_targets, mission_time, planned_gain_series,
                      planned_margins, planned_rate_series, to_dbm, tracking_error, true_rate_series)

NOTES = 'figure_notes.csv'
SCENE = 'scene.csv'
SLOTS = 'slots.csv'
BEAMS = 'beam_map_beams.csv'
TARGETS = 'beam_map_targets.csv'
# the scenario's scalars the beam map needs (eq. 12 over the ground), kept as notes
SCENARIO_SCALARS = ('altitude', 'num_antennas', 'p_max_w', 'beta0', 'noise_power_w', 'path_loss_exponent',
                    'v_max', 'horizon_s', 'num_slots')


# --------------------------------------------------------------------------- CSV
def write_csv(path: Path, columns: Mapping[str, Any]) -> Path:
    """Equal-length columns (shorter ones padded empty) with a header naming each column."""
    cols = {k: np.asarray(v).ravel() if np.ndim(v) else np.asarray([v]) for k, v in columns.items()}
    n = max((len(v) for v in cols.values()), default=0)
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(list(cols))
        for i in range(n):
            w.writerow([_cell(v[i]) if i < len(v) else '' for v in cols.values()])
    return path


def _cell(x: Any) -> str:
    if isinstance(x, (float, np.floating)):
        return '' if not np.isfinite(x) else format(float(x), '.10g')
    return str(x.item() if isinstance(x, np.generic) else x)


def _float(v: str) -> float:
    try:
        return float(v)
    except ValueError:   # '' (a missing value) or a text column
        return float('nan')


def _floats(values: list[str]) -> np.ndarray:
    return np.array([_float(v) for v in values], float)


# --------------------------------------------------------------------------- writing (analysis)
def write_figure_data(data: MissionData, metrics: dict[str, Any],
                      beams_in_force: Mapping[int, tuple[np.ndarray, np.ndarray]] | None,
                      figdir: Path) -> list[Path]:
    """Every series the mission figures plot, from the bag's data and the metrics, as CSV in
    ``figdir``; returns the files written (those the data allows)."""
    figdir.mkdir(parents=True, exist_ok=True)
    for old in figdir.glob('*.csv'):   # a re-analysis must not leave another bag's series behind
        old.unlink()
    t0 = float(metrics['time_alignment']['plan_start_sim_time_s'])
    out = [write_csv(figdir / NOTES, _notes(data, metrics))]
    scn = data.scenario
    if scn is not None:
        rows: dict[str, list] = {k: [] for k in ('kind', 'index', 'x_m', 'y_m', 'z_m', 'weight',
                                                 'threshold_w')}
        for kind, pts, extra in (('user', scn['users'], scn['user_weights']),
                                 ('target', scn['targets'], scn['gain_thresholds_w']),
                                 ('start', np.reshape(scn['start'], (1, 3)), [np.nan]),
                                 ('goal', np.reshape(scn['goal'], (1, 3)), [np.nan])):
            for k, p in enumerate(np.asarray(pts, float)):
                x = float(extra[k]) if k < len(extra) else np.nan
                for key, v in zip(rows, (kind, k, p[0], p[1], p[2], x if kind == 'user' else np.nan,
                                         x if kind == 'target' else np.nan)):
                    rows[key].append(v)
        out.append(write_csv(figdir / SCENE, rows))
    if data.schedule is not None and len(data.schedule['start']):
        out.append(write_csv(figdir / SLOTS, {'start_s': data.schedule['start'], 'end_s': data.schedule['end']}))
    if data.waypoints is not None:
        p = data.waypoints['position']
        out.append(write_csv(figdir / 'trajectory_planned.csv',
                             {'t_s': data.waypoints['t'], 'x_m': p[:, 0], 'y_m': p[:, 1], 'z_m': p[:, 2]}))
    if data.odometry is not None and len(data.odometry):
        q = data.odometry.values['position']
        out.append(write_csv(figdir / 'trajectory_actual.csv',
                             {'t_s': mission_time(data.odometry.stamp_s, t0), 'x_m': q[:, 0], 'y_m': q[:, 1],
                              'z_m': q[:, 2]}))
    out += _sensing(data, metrics, t0, figdir)
    out += _gain(data, metrics, t0, figdir)
    out += _rates(data, t0, figdir)
    out += _tracks(data, t0, figdir)
    err = tracking_error(data, t0)
    if err is not None:
        out.append(write_csv(figdir / 'tracking_error.csv', {'t_s': err[0], 'error_mm': err[1] * 1e3}))
    out += _beam_map(data, beams_in_force, t0, figdir)
    return out


def _notes(data: MissionData, m: dict[str, Any]) -> dict[str, list]:
    w = m.get('worst_target') or {}
    th = m.get('theta_th_dbm')
    pr, pg = planned_rate_series(data), planned_gain_series(data)
    notes: dict[str, Any] = {
        'scheme': m.get('scheme') or '', 'theta_th_dbm': th if isinstance(th, float) else None,
        'actual_avg_rate': m.get('actual_avg_rate'), 'planned_avg_rate': m.get('planned_avg_rate'),
        'worst_target_index': w.get('index'), 'worst_target_time_s': w.get('time_s'),
        'worst_target_margin_db': w.get('margin_db'),
        'fig8_target': m.get('fig8_target'), 'fig8_tied_targets': ' '.join(str(k) for k in m.get('fig8_tied_targets') or []),
        'zero_rate_users': ' '.join(str(k) for k in m.get('zero_rate_users') or []),
        'tracking_rms_error_m': m.get('tracking_rms_error_m'), 'tracking_max_error_m': m.get('tracking_max_error_m'),
        'planned_rate_method': pr[3] if pr is not None else '', 'planned_gain_method': pg[2] if pg is not None else ''}
    if data.scenario is not None:
        notes['scenario_name'] = data.scenario.get('name') or ''
        notes.update({k: data.scenario[k] for k in SCENARIO_SCALARS})
    return {'key': list(notes), 'value': ['' if v is None else _cell(v) for v in notes.values()]}


def _sensing(data: MissionData, m: dict[str, Any], t0: float, figdir: Path) -> list[Path]:
    am = actual_margins(data, t0)
    if am is None:
        return []
    t, mar = am
    worst = mar.min(axis=1)
    cols: dict[str, Any] = {'t_s': t, 'worst_margin_db': worst, 'worst_target': mar.argmin(axis=1),
                            'violated': (worst < 0).astype(int)}
    cols.update({f'margin_db_target_{j}': mar[:, j] for j in range(mar.shape[1])})
    out = [write_csv(figdir / 'sensing_margin.csv', cols)]
    intervals = m.get('violation_intervals') or []
    out.append(write_csv(figdir / 'sensing_violations.csv', {
        'start_s': [iv['start_s'] for iv in intervals], 'end_s': [iv['end_s'] for iv in intervals],
        'targets': [' '.join(str(j) for j in iv['targets']) for iv in intervals],
        'min_margin_db': [iv['min_margin_db'] for iv in intervals],
        'in_plan': [iv.get('in_plan') for iv in intervals]}))
    pm = planned_margins(data)
    if pm is not None:
        tp, mp, _method = pm
        out.append(write_csv(figdir / 'sensing_margin_planned.csv', {
            't_s': tp, 'planned_worst_margin_db': mp.min(axis=1), 'planned_worst_target': mp.argmin(axis=1),
            **{f'planned_margin_db_target_{j}': mp[:, j] for j in range(mp.shape[1])}}))
    return out


def _gain(data: MissionData, m: dict[str, Any], t0: float, figdir: Path) -> list[Path]:
    g = data.gains
    if g is None or not len(g):
        return []
    j = m.get('fig8_target')
    if j is None or j >= g.values['gains'].shape[1]:
        j = int(np.argmin(g.values['gains'].min(axis=0)))  # no scenario: the weakest target
    out = [write_csv(figdir / 'beam_gain.csv', {'t_s': mission_time(g.stamp_s, t0),
                                               f'gain_dbm_target_{j}': to_dbm(g.values['gains'][:, j]),
                                               'threshold_dbm': to_dbm(g.values['thresholds'][:, j])})]
    pg = planned_gain_series(data)
    if pg is not None and pg[1].shape[1] > j:
        out.append(write_csv(figdir / 'beam_gain_planned.csv',
                             {'t_s': pg[0], f'planned_gain_dbm_target_{j}': to_dbm(pg[1][:, j])}))
    return out


def _rates(data: MissionData, t0: float, figdir: Path) -> list[Path]:
    out = []
    true = true_rate_series(data, t0)
    if true is not None:   # per-user rate over time at the users' true positions (issue 26)
        t, wsr, ur, present = true
        out.append(write_csv(figdir / 'user_rates_true.csv', {
            't_s': t, 'weighted_sum_rate_bps_hz': wsr,
            **{f'rate_bps_hz_user_{k}': ur[:, k] for k in range(ur.shape[1])},
            **{f'present_user_{k}': present[:, k].astype(int) for k in range(ur.shape[1])}}))
    r = data.rates
    if r is None or not len(r):
        return out
    ur = r.values['user_rates']
    out += [write_csv(figdir / 'user_rates.csv', {
        't_s': mission_time(r.stamp_s, t0), 'weighted_sum_rate_bps_hz': r.values['wsr'],
        **{f'rate_bps_hz_user_{k}': ur[:, k] for k in range(ur.shape[1])}})]
    prs = planned_rate_series(data)
    if prs is not None:
        tp, wp, urp, _method = prs
        cols = {'t_s': tp, 'planned_weighted_sum_rate_bps_hz': wp}
        if urp is not None and urp.ndim == 2:
            cols.update({f'planned_rate_bps_hz_user_{k}': urp[:, k] for k in range(urp.shape[1])})
        out.append(write_csv(figdir / 'user_rates_planned.csv', cols))
    return out


def _tracks(data: MissionData, t0: float, figdir: Path) -> list[Path]:
    """The users' true tracks (isac/world/users) and their reports (isac/users), long format."""
    out = []
    wu = data.world_users
    if wu is not None and len(wu['stamp']):
        L, M = wu['stamp'].shape
        # one row per message and user: the message's stamp (a user carried forward keeps its sample)
        t = np.repeat(mission_time(wu['stamp'].max(axis=1), t0), M)
        out.append(write_csv(figdir / 'user_tracks_true.csv', {
            't_s': t, 'user': np.tile(np.arange(M), L), 'x_m': wu['positions'][..., 0].ravel(),
            'y_m': wu['positions'][..., 1].ravel(), 'present': wu['present'].ravel().astype(int)}))
    rep = data.user_reports
    if rep is not None and len(rep['user']):
        out.append(write_csv(figdir / 'user_tracks_reported.csv', {
            'receipt_t_s': mission_time(rep['receipt'], t0), 'report_t_s': mission_time(rep['stamp'], t0),
            'user': rep['user'], 'x_m': rep['positions'][:, 0], 'y_m': rep['positions'][:, 1],
            'present': rep['present'].astype(int)}))
    return out


def _beam_map(data: MissionData, beams_in_force: Mapping[int, tuple[np.ndarray, np.ndarray]] | None,
              t0: float, figdir: Path) -> list[Path]:
    """The beams in force per slot (those of the scenario's shape) and every target's gain."""
    from .beam_map import beams_of_mission
    out: list[Path] = []
    if data.scenario is not None:
        shape = (len(data.scenario['users']), int(data.scenario['num_antennas']))
        cols: dict[str, list] = {k: [] for k in ('slot', 'matrix', 'row', 'col', 're', 'im')}
        for slot, (w, gd) in sorted(beams_of_mission(data, beams_in_force).items()):
            w, gd = np.asarray(w), np.asarray(gd)
            if w.shape != shape or gd.shape != (shape[1], shape[1]):
                continue   # not this scenario's beams
            for name, mat in (('w', w), ('gd', gd)):
                for (r, c), v in np.ndenumerate(mat):
                    for key, x in zip(cols, (slot, name, r, c, v.real, v.imag)):
                        cols[key].append(x)
        if cols['slot']:
            out.append(write_csv(figdir / BEAMS, cols))
    g = data.gains
    if g is not None and len(g):
        gw, th = g.values['gains'], g.values['thresholds']
        out.append(write_csv(figdir / TARGETS, {'t_s': mission_time(g.stamp_s, t0),
                                               **{f'gain_w_target_{j}': gw[:, j] for j in range(gw.shape[1])},
                                               **{f'threshold_w_target_{j}': th[:, j] for j in range(th.shape[1])}}))
    return out


# --------------------------------------------------------------------------- reading (drawing)
class FigureData:
    """The CSVs of ``figdir`` as arrays: what the figures are drawn from, and nothing else."""

    def __init__(self, figdir: Path) -> None:
        self.dir = Path(figdir)
        self._cache: dict[str, dict[str, list[str]] | None] = {}
        raw = self.text(NOTES) or {'key': [], 'value': []}
        self.notes: dict[str, str] = dict(zip(raw['key'], raw['value']))

    def text(self, name: str) -> dict[str, list[str]] | None:
        """Column -> cells (strings) of ``name``, or None if the file is absent."""
        if name not in self._cache:
            path = self.dir / name
            if not path.is_file():
                self._cache[name] = None
            else:
                with open(path, newline='') as fh:
                    rows = list(csv.reader(fh))
                head, body = (rows[0], rows[1:]) if rows else ([], [])
                self._cache[name] = {h: [r[i] if i < len(r) else '' for r in body] for i, h in enumerate(head)}
        return self._cache[name]

    def table(self, name: str) -> dict[str, np.ndarray] | None:
        """Column -> floats ('' is NaN) of ``name``, or None if the file is absent."""
        raw = self.text(name)
        return None if raw is None else {k: _floats(v) for k, v in raw.items()}

    def columns(self, name: str, prefix: str) -> np.ndarray | None:
        """The columns ``prefix0, prefix1, ...`` of ``name`` as (L, n), in index order."""
        tab = self.table(name)
        if tab is None:
            return None
        keys = sorted((k for k in tab if k.startswith(prefix) and k[len(prefix):].isdigit()),
                      key=lambda k: int(k[len(prefix):]))
        return np.column_stack([tab[k] for k in keys]) if keys else np.zeros((len(next(iter(tab.values()), [])), 0))

    def note(self, key: str) -> float | None:
        v = self.notes.get(key, '')
        return float(v) if v != '' else None

    def note_ints(self, key: str) -> list[int]:
        return [int(x) for x in self.notes.get(key, '').split()]

    def points(self, kind: str) -> np.ndarray:
        """(K, 3) positions of the scene's ``kind`` (user, target, start, goal), by index."""
        raw = self.text(SCENE)
        if raw is None:
            return np.zeros((0, 3))
        sel = [i for i, k in enumerate(raw['kind']) if k == kind]
        sel.sort(key=lambda i: int(raw['index'][i]))
        return np.array([[float(raw[c][i]) for c in ('x_m', 'y_m', 'z_m')] for i in sel]).reshape(-1, 3)

    def scenario(self) -> dict[str, Any] | None:
        """The scenario as the analysis reads it from the bag (:func:`load_mission`), or None."""
        tab = self.table(SCENE)
        if tab is None or any(self.note(k) is None for k in SCENARIO_SCALARS):
            return None
        users, targets = self.points('user'), self.points('target')
        kinds = self.text(SCENE)['kind']
        order = {kind: sorted((i for i, k in enumerate(kinds) if k == kind), key=lambda i: tab['index'][i])
                 for kind in ('user', 'target')}
        scn: dict[str, Any] = {k: self.note(k) for k in SCENARIO_SCALARS}
        scn.update({'name': self.notes.get('scenario_name', ''), 'num_antennas': int(scn['num_antennas']),
                    'num_slots': int(scn['num_slots']), 'users': users, 'targets': targets,
                    'user_weights': tab['weight'][order['user']],
                    'gain_thresholds_w': tab['threshold_w'][order['target']],
                    'start': self.points('start')[0].tolist(), 'goal': self.points('goal')[0].tolist()})
        return scn

    def beams(self) -> dict[int, tuple[np.ndarray, np.ndarray]]:
        """Slot -> (W (M, N), G_d (N, N)) in force, from ``beam_map_beams.csv`` (empty if absent)."""
        raw = self.text(BEAMS)
        if raw is None:
            return {}
        cells: dict[tuple[int, str], dict[tuple[int, int], complex]] = {}
        for s, name, r, c, re, im in zip(raw['slot'], raw['matrix'], raw['row'], raw['col'], raw['re'], raw['im']):
            cells.setdefault((int(s), name), {})[(int(r), int(c))] = complex(float(re), float(im))
        out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        for slot in sorted({s for s, _ in cells}):
            mats = []
            for name in ('w', 'gd'):
                d = cells.get((slot, name), {})
                shape = (max(r for r, _ in d) + 1, max(c for _, c in d) + 1) if d else (0, 0)
                m = np.zeros(shape, complex)
                for (r, c), v in d.items():
                    m[r, c] = v
                mats.append(m)
            out[slot] = (mats[0], mats[1])
        return out

    def slot_edges(self) -> np.ndarray:
        """Slot boundaries [s] (start of each slot and the end of the last), empty if unknown."""
        tab = self.table(SLOTS)
        if tab is None or not len(tab['start_s']):
            return np.zeros(0)
        return np.r_[tab['start_s'], tab['end_s'][-1:]]
