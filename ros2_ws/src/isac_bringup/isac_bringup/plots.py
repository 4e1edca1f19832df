"""The figures of one recorded mission (matplotlib, Agg; no display needed).

Every figure is written as PNG (300 dpi), PDF and SVG, sized for one column of a
two-column paper (3.5 in wide), in the Okabe-Ito colour-blind-safe palette with markers,
and every plotted series is written next to it as CSV (``<figure>*.csv``, one header
line naming each column with its unit) so it can be redrawn. Users and targets are
numbered from 0, as in metrics.json. Time axes are mission time (s from plan start) with
the slot boundaries drawn as thin grey lines.

- ``trajectory``: planned and actual trajectories, users, targets, start, goal, the
  paper's Fig. 8 point and the worst target (paper Figs. 5 and 6).
- ``sensing_margin``: the worst-target margin min_j 10 log10(Theta_r,j / Theta_j^th) over
  time, actual and planned, the envelope of every target's margin, the violation
  intervals shaded and labelled with their targets.
- ``beam_gain``: received beam-pattern gain at the target nearest the Fig. 8 point
  (500, 600) m, actual and planned, with Theta_th (paper Fig. 8).
- ``user_rates``: weighted sum rate in flight and along the plan (the series whose mean is
  ``planned_avg_rate``), and every user's rate as a heat map (a zero-rate user is a row of
  the lowest colour and is labelled).
- ``tracking_error``: |actual - planned| in mm on a log axis.
A figure whose data is missing is skipped (metrics.json's warnings say what is missing).
"""
from __future__ import annotations

import csv
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator

import matplotlib

matplotlib.use('Agg')  # headless: set before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .metrics import (FIG8_POINT, MissionData, actual_margins, mission_time, planned_gain_series,  # noqa: E402
                      planned_margins, planned_rate_series, to_dbm, tracking_error)

# Okabe & Ito (2008): distinguishable with every common colour-vision deficiency
PALETTE = {'black': '#000000', 'orange': '#E69F00', 'sky': '#56B4E9', 'green': '#009E73',
           'yellow': '#F0E442', 'blue': '#0072B2', 'vermillion': '#D55E00', 'purple': '#CC79A7'}
SCHEME_STYLE = {'P0': (PALETTE['vermillion'], 'o', '-'), 'P1': (PALETTE['blue'], 's', '--'),
                'P2': (PALETTE['green'], '^', '-.')}
COLUMN_W = 3.5      # in: one column of a two-column paper
FORMATS = ('png', 'pdf', 'svg')
ACTUAL, PLANNED, LIMIT = PALETTE['blue'], PALETTE['orange'], PALETTE['vermillion']
STYLE = {'font.size': 8, 'axes.titlesize': 8, 'axes.labelsize': 8, 'legend.fontsize': 7,
         'xtick.labelsize': 7, 'ytick.labelsize': 7, 'lines.linewidth': 1.0, 'lines.markersize': 3.5,
         'axes.grid': True, 'grid.alpha': 0.3, 'figure.constrained_layout.use': True,
         'svg.fonttype': 'none'}   # constrained layout: one draw per file (a tight bbox draws twice)


@contextmanager
def style() -> Iterator[None]:
    with plt.rc_context(STYLE):
        yield


def save(fig: Any, path: Path) -> list[Path]:
    """``path`` (.png) and its .pdf and .svg; returns all three."""
    out = []
    for ext in FORMATS:
        p = path.with_suffix('.' + ext)
        fig.savefig(p, dpi=300 if ext == 'png' else None)
        out.append(p)
    plt.close(fig)
    return out


def write_csv(path: Path, columns: dict[str, Any]) -> Path:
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


def _title(m: dict[str, Any], what: str) -> str:
    scheme = m.get('scheme') or '?'
    th = m.get('theta_th_dbm')
    th_s = f', $\\Theta_{{th}}$ = {th:.1f} dBm' if isinstance(th, float) else ''
    return f'{what} ({scheme}{th_s})'


def slot_lines(ax: Any, data: MissionData) -> None:
    """Thin grey lines at the slot boundaries (plan time = mission time)."""
    if data.schedule is None or not len(data.schedule['start']):
        return
    for t in np.r_[data.schedule['start'], data.schedule['end'][-1:]]:
        ax.axvline(t, color='0.6', lw=0.4, ls=':', zorder=0)


def _every(n: int) -> int:
    return max(1, n // 12)


def trajectory(data: MissionData, m: dict[str, Any], path: Path) -> list[Path]:
    if data.waypoints is None and data.odometry is None:
        return []
    scn = data.scenario
    with style():
        fig, ax = plt.subplots(figsize=(COLUMN_W, 3.4))
        if data.waypoints is not None:
            p = data.waypoints['position']
            ax.plot(p[:, 0], p[:, 1], ls='--', color=PLANNED, marker='o', markevery=_every(len(p)),
                    label='planned', zorder=2)
            write_csv(path.with_name('trajectory_planned.csv'),
                      {'t_s': data.waypoints['t'], 'x_m': p[:, 0], 'y_m': p[:, 1], 'z_m': p[:, 2]})
        if data.odometry is not None:
            q = data.odometry.values['position']
            t0 = float(m['time_alignment']['plan_start_sim_time_s'])
            ax.plot(q[:, 0], q[:, 1], ls='-', color=ACTUAL, marker='x', markevery=_every(len(q)),
                    label='actual', zorder=3)
            write_csv(path.with_name('trajectory_actual.csv'),
                      {'t_s': mission_time(data.odometry.stamp_s, t0), 'x_m': q[:, 0], 'y_m': q[:, 1],
                       'z_m': q[:, 2]})
        if scn is not None:
            u, tg = scn['users'], scn['targets']
            if len(u):
                ax.scatter(u[:, 0], u[:, 1], marker='^', s=22, color=PALETTE['green'], label='users', zorder=4)
                for k, (x, y) in enumerate(u[:, :2]):
                    ax.annotate(f'u{k}', (x, y), xytext=(2, 2), textcoords='offset points', fontsize=6)
            if len(tg):
                ax.scatter(tg[:, 0], tg[:, 1], marker='+', s=14, color=PALETTE['black'], lw=0.7,
                           label='targets', zorder=4)
                w = (m.get('worst_target') or {}).get('index')
                if w is not None and w < len(tg):
                    ax.scatter([tg[w, 0]], [tg[w, 1]], marker='o', s=40, facecolors='none',
                               edgecolors=LIMIT, label=f'worst target {w}', zorder=5)
            ax.scatter([FIG8_POINT[0]], [FIG8_POINT[1]], marker='D', s=18, facecolors='none',
                       edgecolors=PALETTE['purple'], label=f'Fig. 8 point ({FIG8_POINT[0]:g}, {FIG8_POINT[1]:g})',
                       zorder=5)
            ax.scatter(*scn['start'][:2], marker='s', s=22, color=PALETTE['black'], label='start', zorder=5)
            ax.scatter(*scn['goal'][:2], marker='*', s=45, color=PALETTE['black'], label='goal', zorder=5)
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        ax.set_aspect('equal', adjustable='datalim')
        # below the axes: a closed trajectory leaves no free corner inside them
        fig.legend(loc='outside lower center', ncol=3, frameon=False)
        ax.set_title(_title(m, 'Trajectories'))
        return save(fig, path)


def sensing_margin(data: MissionData, m: dict[str, Any], t0: float, path: Path) -> list[Path]:
    am = actual_margins(data, t0)
    if am is None:
        return []
    t, mar = am
    worst = mar.min(axis=1)
    wj = mar.argmin(axis=1)
    cols: dict[str, Any] = {'t_s': t, 'worst_margin_db': worst, 'worst_target': wj,
                            'violated': (worst < 0).astype(int)}
    for j in range(mar.shape[1]):
        cols[f'margin_db_target_{j}'] = mar[:, j]
    write_csv(path.with_name('sensing_margin.csv'), cols)
    pm = planned_margins(data)
    intervals = m.get('violation_intervals') or []
    write_csv(path.with_name('sensing_violations.csv'), {
        'start_s': [iv['start_s'] for iv in intervals], 'end_s': [iv['end_s'] for iv in intervals],
        'targets': [' '.join(str(j) for j in iv['targets']) for iv in intervals],
        'min_margin_db': [iv['min_margin_db'] for iv in intervals],
        'in_plan': [iv.get('in_plan') for iv in intervals]})
    with style():
        fig, ax = plt.subplots(figsize=(COLUMN_W, 2.5))
        slot_lines(ax, data)
        ax.fill_between(t, mar.min(axis=1), mar.max(axis=1), color=PALETTE['sky'], alpha=0.25, lw=0,
                        label=f'envelope, {mar.shape[1]} targets')
        for iv in intervals:
            ax.axvspan(iv['start_s'], iv['end_s'], color=LIMIT, alpha=0.18, lw=0)
        if intervals:
            ax.plot([], [], color=LIMIT, alpha=0.4, lw=4, label='below $\\Theta_{th}$ in flight')
        if pm is not None:
            tp, mp, method = pm
            pw = mp.min(axis=1)
            write_csv(path.with_name('sensing_margin_planned.csv'),
                      {'t_s': tp, 'planned_worst_margin_db': pw, 'planned_worst_target': mp.argmin(axis=1),
                       **{f'planned_margin_db_target_{j}': mp[:, j] for j in range(mp.shape[1])}})
            ax.plot(tp, pw, color=PLANNED, ls='--', marker='s', markevery=_every(len(tp)),
                    label='worst, planned' + (' (slot design)' if method == 'slot_design' else ''))
        ax.plot(t, worst, color=ACTUAL, marker='o', markevery=_every(len(t)), label='worst, actual')
        ax.axhline(0.0, color=PALETTE['black'], lw=0.8, label='$\\Theta_{th}$ (0 dB)')
        w = m.get('worst_target') or {}
        if w.get('time_s') is not None:
            ax.annotate(f"target {w['index']}: {w['margin_db']:+.2f} dB\nat t = {w['time_s']:.2f} s",
                        (w['time_s'], w['margin_db']), xytext=(10, 6), textcoords='offset points', fontsize=6,
                        va='bottom', ha='left', arrowprops={'arrowstyle': '-', 'lw': 0.5},
                        bbox={'boxstyle': 'round,pad=0.2', 'fc': 'white', 'ec': 'none', 'alpha': 0.8})
        lo, hi = ax.get_ylim()
        for iv in intervals:
            ax.text(0.5 * (iv['start_s'] + iv['end_s']), hi, 'T' + ','.join(str(j) for j in iv['targets']),
                    ha='center', va='bottom', fontsize=5.5, color=LIMIT, clip_on=False)
        ax.set_xlabel('mission time [s]')
        ax.set_ylabel('gain margin [dB]')
        fig.legend(loc='outside lower center', ncol=2, frameon=False)
        ax.set_title(_title(m, 'Worst-target sensing margin'), pad=9)
        return save(fig, path)


def beam_gain(data: MissionData, m: dict[str, Any], t0: float, path: Path) -> list[Path]:
    g = data.gains
    if g is None or not len(g):
        return []
    j = m.get('fig8_target')
    if j is None or j >= g.values['gains'].shape[1]:
        j = int(np.argmin(g.values['gains'].min(axis=0)))  # no scenario: the weakest target
    t = mission_time(g.stamp_s, t0)
    gd = to_dbm(g.values['gains'][:, j])
    thd = to_dbm(g.values['thresholds'][:, j])
    write_csv(path.with_name('beam_gain.csv'), {'t_s': t, f'gain_dbm_target_{j}': gd, 'threshold_dbm': thd})
    pos = ''
    if data.scenario is not None and j < len(data.scenario['targets']):
        x, y = data.scenario['targets'][j, :2]
        pos = f' at ({x:g}, {y:g}) m'
    with style():
        fig, ax = plt.subplots(figsize=(COLUMN_W, 2.4))
        slot_lines(ax, data)
        pg = planned_gain_series(data)
        if pg is not None and pg[1].shape[1] > j:
            tp, gp, method = pg
            write_csv(path.with_name('beam_gain_planned.csv'), {'t_s': tp, f'planned_gain_dbm_target_{j}': to_dbm(gp[:, j])})
            ax.plot(tp, to_dbm(gp[:, j]), color=PLANNED, ls='--', marker='s', markevery=_every(len(tp)),
                    label='planned' + (' (slot design points)' if method == 'slot_design' else ''))
        ax.plot(t, gd, color=ACTUAL, marker='o', markevery=_every(len(t)), label='actual')
        ax.plot(t, thd, color=PALETTE['black'], lw=0.8, label='$\\Theta_{th}$')
        ax.set_xlabel('mission time [s]')
        ax.set_ylabel('received beam-pattern gain [dBm]')
        ax.legend(loc='best', frameon=True, framealpha=0.8)
        tied = m.get('fig8_tied_targets') or []
        tie = f'; tied: {", ".join(str(k) for k in tied)}' if len(tied) > 1 else ''
        ax.set_title(_title(m, f'Gain at target {j}{pos}') +
                     f'\nnearest the Fig. 8 point ({FIG8_POINT[0]:g}, {FIG8_POINT[1]:g}) m{tie}')
        return save(fig, path)


def user_rates(data: MissionData, m: dict[str, Any], t0: float, path: Path) -> list[Path]:
    r = data.rates
    if r is None or not len(r):
        return []
    t = mission_time(r.stamp_s, t0)
    ur = r.values['user_rates']
    write_csv(path.with_name('user_rates.csv'),
              {'t_s': t, 'weighted_sum_rate_bps_hz': r.values['wsr'],
               **{f'rate_bps_hz_user_{k}': ur[:, k] for k in range(ur.shape[1])}})
    prs = planned_rate_series(data)
    with style():
        fig, (ax, hm) = plt.subplots(2, 1, figsize=(COLUMN_W, 3.6), sharex=True,
                                     gridspec_kw={'height_ratios': [1.2, 1.0]})
        slot_lines(ax, data)
        ra = m.get('actual_avg_rate')
        ax.plot(t, r.values['wsr'], color=ACTUAL, marker='o', markevery=_every(len(t)),
                label='actual' + (f', $R_{{ave}}$ = {ra:.2f}' if ra is not None else ''))
        if prs is not None:
            tp, wp, urp, method = prs
            cols = {'t_s': tp, 'planned_weighted_sum_rate_bps_hz': wp}
            if urp is not None and urp.ndim == 2:
                cols.update({f'planned_rate_bps_hz_user_{k}': urp[:, k] for k in range(urp.shape[1])})
            write_csv(path.with_name('user_rates_planned.csv'), cols)
            rp = m.get('planned_avg_rate')
            ax.plot(tp, wp, color=PLANNED, ls='--', marker='s', markevery=_every(len(tp)),
                    label='planned along the plan' + (f', $R_{{ave}}$ = {rp:.2f}' if rp is not None else ''))
        ax.set_ylabel('weighted sum rate\n[bits/s/Hz]')
        ax.legend(loc='lower center', bbox_to_anchor=(0.5, 1.0), ncol=1, frameon=False)   # above: no data hidden
        fig.suptitle(_title(m, 'Rates'), fontsize=8)
        edges = np.r_[t[0], 0.5 * (t[1:] + t[:-1]), t[-1]] if len(t) > 1 else np.array([t[0], t[0] + 1])
        im = hm.pcolormesh(edges, np.arange(ur.shape[1] + 1) - 0.5, ur.T, cmap='viridis', shading='flat',
                           vmin=0.0)
        hm.set_yticks(range(ur.shape[1]))
        zero = set(m.get('zero_rate_users') or [])
        hm.set_yticklabels([f'{k}' + (' (zero)' if k in zero else '') for k in range(ur.shape[1])])
        hm.set_ylabel('user (0-based)')
        hm.grid(False)
        hm.set_xlabel('mission time [s]')
        # one colour bar beside both panels (lower half): their time axes keep the same width
        cb = fig.colorbar(im, ax=[ax, hm], shrink=0.45, anchor=(0.0, 0.0), pad=0.02)
        cb.set_label('rate [bits/s/Hz]')
        return save(fig, path)


def tracking(data: MissionData, m: dict[str, Any], t0: float, path: Path) -> list[Path]:
    err = tracking_error(data, t0)
    if err is None:
        return []
    mm = err[1] * 1e3
    write_csv(path.with_name('tracking_error.csv'), {'t_s': err[0], 'error_mm': mm})
    positive = mm[mm > 0]
    # exact zeros cannot sit on a log axis: they are drawn at a floor a decade below the
    # smallest non-zero error (or 1e-6 mm), and the legend says so
    floor = float(positive.min()) / 10 if positive.size else 1e-6
    with style():
        fig, ax = plt.subplots(figsize=(COLUMN_W, 2.3))
        slot_lines(ax, data)
        ax.semilogy(err[0], np.maximum(mm, floor), color=ACTUAL, marker='o',
                    markevery=_every(len(mm)), label='|actual - planned|')
        if (mm <= 0).any():
            ax.axhline(floor, color='0.5', lw=0.6, ls=':', label=f'exact zeros drawn at {floor:.2g} mm')
        ax.set_xlabel('mission time [s]')
        ax.set_ylabel('tracking error [mm]')
        ax.legend(loc='best', frameon=True, framealpha=0.8)
        rms, mx = m.get('tracking_rms_error_m'), m.get('tracking_max_error_m')
        stats = f'\nRMS {rms * 1e3:.3g} mm, max {mx * 1e3:.3g} mm' if rms is not None and mx is not None else ''
        ax.set_title(_title(m, 'Tracking error') + stats)
        return save(fig, path)


def make_figures(data: MissionData, metrics: dict[str, Any], outdir: Path) -> list[Path]:
    """Write every figure the data allows into ``outdir`` (PNG, PDF, SVG, CSV data);
    returns the figure files."""
    outdir.mkdir(parents=True, exist_ok=True)
    t0 = float(metrics['time_alignment']['plan_start_sim_time_s'])
    made = [*trajectory(data, metrics, outdir / 'trajectory.png'),
            *sensing_margin(data, metrics, t0, outdir / 'sensing_margin.png'),
            *beam_gain(data, metrics, t0, outdir / 'beam_gain.png'),
            *user_rates(data, metrics, t0, outdir / 'user_rates.png'),
            *tracking(data, metrics, t0, outdir / 'tracking_error.png')]
    return made
