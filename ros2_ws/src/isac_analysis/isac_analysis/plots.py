"""The figures of one recorded mission, drawn from its CSVs (matplotlib, Agg; no display needed).

The style (:mod:`isac_analysis.figstyle`): one column (3.5 in) wide, the beam map two
(7.16 in); PNG 300 dpi, PDF with Type 42 fonts, SVG; ``paper`` draws no titles.

The mission figures are drawn only from the CSVs of ``OUT/figures`` (written by
:func:`isac_analysis.figure_data.write_figure_data`), by ``isac analyze``/``isac mission``
and by ``isac figures OUT`` alike. Users and targets are numbered from 0, as in metrics.json.
Time axes are mission time (s from plan start) with the slot boundaries drawn as thin grey lines.

- ``trajectory``: planned and actual trajectories, users, targets, start, goal, the
  paper's Fig. 8 point and the worst target (paper Figs. 5 and 6).
- ``sensing_margin``: the worst-target margin min_j 10 log10(Theta_r,j / Theta_j^th) over
  time, actual and planned, the envelope of every target's margin, the violation
  intervals shaded and labelled with their targets, the worst point annotated below it.
- ``beam_gain``: received beam-pattern gain at the target nearest the Fig. 8 point
  (500, 600) m, actual and planned, with Theta_th (paper Fig. 8).
- ``user_rates``: weighted sum rate in flight and along the plan (the series whose mean is
  ``planned_avg_rate``), and every user's rate as a heat map (a zero-rate user is a row of
  the lowest colour and is labelled).
- ``tracking_error``: |actual - planned| in mm on a log axis.
- ``user_tracks`` (bags with the ground truth): every user's true track (isac/world/users) and the
  positions it reported (isac/users), start and end marked, the absent stretches left out.
- ``user_rates_true`` (bags with the ground truth): every user's rate (11) over time at its true
  position, with the beams in force (``user_rates_true.csv``), and the weighted sum rate.
- ``beam_map``: the eq. (12) gain on the ground at the worst-margin instant (first, named)
  and three others; ``flight.gif`` the same over the flight (:mod:`isac_analysis.animation`).
A figure whose data is missing is skipped (metrics.json's warnings say what is missing).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Callable

import matplotlib

matplotlib.use('Agg')  # headless: set before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .figstyle import (ACTUAL, COLUMN_W, DPI, FORMATS, LIMIT, PALETTE, PLANNED,  # noqa: E402,F401
                       STYLES, TWO_COLUMN_W, save, set_title, style, suptitle)   # (re-exported: plots' users)
from .figure_data import FigureData, write_csv  # noqa: E402,F401 - write_csv: the figures' CSV writer
from .metrics import FIG8_POINT  # noqa: E402


def _title(fd: FigureData, what: str) -> str:
    scheme = fd.notes.get('scheme') or '?'
    th = fd.note('theta_th_dbm')
    th_s = f', $\\Theta_{{th}}$ = {th:.1f} dBm' if th is not None else ''
    return f'{what} ({scheme}{th_s})'


def slot_lines(ax: Any, fd: FigureData) -> None:
    """Thin grey lines at the slot boundaries (plan time = mission time)."""
    for t in fd.slot_edges():
        ax.axvline(t, color='0.6', lw=0.4, ls=':', zorder=0)


def _every(n: int) -> int:
    return max(1, n // 12)


def trajectory(fd: FigureData) -> Any:
    plan, flown = fd.table('trajectory_planned.csv'), fd.table('trajectory_actual.csv')
    if plan is None and flown is None:
        return None
    fig, ax = plt.subplots(figsize=(COLUMN_W, 3.4))
    if plan is not None:
        ax.plot(plan['x_m'], plan['y_m'], ls='--', color=PLANNED, marker='o', markevery=_every(len(plan['x_m'])),
                label='planned', zorder=2)
    if flown is not None:
        ax.plot(flown['x_m'], flown['y_m'], ls='-', color=ACTUAL, marker='x', markevery=_every(len(flown['x_m'])),
                label='actual', zorder=3)
    if fd.table('scene.csv') is not None:
        u, tg = fd.points('user'), fd.points('target')
        if len(u):
            ax.scatter(u[:, 0], u[:, 1], marker='^', s=22, color=PALETTE['green'], label='users', zorder=4)
            for k, (x, y) in enumerate(u[:, :2]):
                ax.annotate(f'u{k}', (x, y), xytext=(2, 2), textcoords='offset points', fontsize=6)
        if len(tg):
            ax.scatter(tg[:, 0], tg[:, 1], marker='+', s=14, color=PALETTE['black'], lw=0.7,
                       label='targets', zorder=4)
            w = fd.note('worst_target_index')
            if w is not None and int(w) < len(tg):
                w = int(w)
                ax.scatter([tg[w, 0]], [tg[w, 1]], marker='o', s=40, facecolors='none',
                           edgecolors=LIMIT, label=f'worst target {w}', zorder=5)
        ax.scatter([FIG8_POINT[0]], [FIG8_POINT[1]], marker='D', s=18, facecolors='none',
                   edgecolors=PALETTE['purple'], label=f'Fig. 8 point ({FIG8_POINT[0]:g}, {FIG8_POINT[1]:g})',
                   zorder=5)
        for kind, mk, s in (('start', 's', 22), ('goal', '*', 45)):
            p = fd.points(kind)
            if len(p):
                ax.scatter(p[:1, 0], p[:1, 1], marker=mk, s=s, color=PALETTE['black'], label=kind, zorder=5)
    return _map_axes(fig, ax, fd, 'Trajectories')


def _map_axes(fig: Any, ax: Any, fd: FigureData, title: str) -> Any:
    """A map figure's axes (metres, equal aspect) with its legend below them: a closed trajectory
    leaves no free corner inside them."""
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_aspect('equal', adjustable='datalim')
    fig.legend(loc='outside lower center', ncol=3, frameon=False)
    set_title(ax, _title(fd, title))
    return fig


def sensing_margin(fd: FigureData) -> Any:
    tab = fd.table('sensing_margin.csv')
    if tab is None or not len(tab['t_s']):
        return None
    t, worst, mar = tab['t_s'], tab['worst_margin_db'], fd.columns('sensing_margin.csv', 'margin_db_target_')
    viol = fd.text('sensing_violations.csv') or {'start_s': [], 'end_s': [], 'targets': []}
    intervals = [(float(a), float(b), s.split()) for a, b, s in zip(viol['start_s'], viol['end_s'], viol['targets'])]
    fig, ax = plt.subplots(figsize=(COLUMN_W, 2.5))
    slot_lines(ax, fd)
    ax.fill_between(t, mar.min(axis=1), mar.max(axis=1), color=PALETTE['sky'], alpha=0.25, lw=0,
                    label=f'envelope, {mar.shape[1]} targets')
    for a, b, _ in intervals:
        ax.axvspan(a, b, color=LIMIT, alpha=0.18, lw=0)
    if intervals:
        ax.plot([], [], color=LIMIT, alpha=0.4, lw=4, label='below $\\Theta_{th}$ in flight')
    plan = fd.table('sensing_margin_planned.csv')
    if plan is not None:
        tp = plan['t_s']
        design = fd.notes.get('planned_gain_method') == 'slot_design'
        ax.plot(tp, plan['planned_worst_margin_db'], color=PLANNED, ls='--', marker='s', markevery=_every(len(tp)),
                label='worst, planned' + (' (slot design)' if design else ''))
    ax.plot(t, worst, color=ACTUAL, marker='o', markevery=_every(len(t)), label='worst, actual', gid='worst-actual')
    ax.axhline(0.0, color=PALETTE['black'], lw=0.8, label='$\\Theta_{th}$ (0 dB)')
    lo, hi = ax.get_ylim()
    wt, wm, wj = fd.note('worst_target_time_s'), fd.note('worst_target_margin_db'), fd.note('worst_target_index')
    if wt is not None and wm is not None and wj is not None:
        # the worst point is the curve's minimum: its note goes below it, in room made under the
        # curve, so it covers no part of it (on the side of the axis with more room)
        ax.set_ylim(lo - 0.45 * (hi - lo), hi)
        right = wt > 0.5 * (t.min() + t.max())
        ax.annotate(f'target {int(wj)}: {wm:+.2f} dB at t = {wt:.2f} s', (wt, wm), xytext=(0, -9),
                    textcoords='offset points', fontsize=6, va='top', ha='right' if right else 'left',
                    arrowprops={'arrowstyle': '-', 'lw': 0.5}, gid='worst-note',
                    bbox={'boxstyle': 'round,pad=0.2', 'fc': 'white', 'ec': 'none', 'alpha': 0.8})
    for a, b, js in intervals:
        ax.text(0.5 * (a + b), 1.0, 'T' + ','.join(js), transform=ax.get_xaxis_transform(),
                ha='center', va='bottom', fontsize=5.5, color=LIMIT, clip_on=False)
    ax.set_xlabel('mission time [s]')
    ax.set_ylabel('gain margin [dB]')
    fig.legend(loc='outside lower center', ncol=2, frameon=False)
    set_title(ax, _title(fd, 'Worst-target sensing margin'), pad=9)
    return fig


def beam_gain(fd: FigureData) -> Any:
    tab = fd.table('beam_gain.csv')
    if tab is None or not len(tab['t_s']):
        return None
    key = next(k for k in tab if k.startswith('gain_dbm_target_'))
    j = int(key.rsplit('_', 1)[1])
    t, gd, thd = tab['t_s'], tab[key], tab['threshold_dbm']
    tg = fd.points('target')
    pos = f' at ({tg[j, 0]:g}, {tg[j, 1]:g}) m' if j < len(tg) else ''
    fig, ax = plt.subplots(figsize=(COLUMN_W, 2.4))
    slot_lines(ax, fd)
    plan = fd.table('beam_gain_planned.csv')
    if plan is not None:
        design = fd.notes.get('planned_gain_method') == 'slot_design'
        ax.plot(plan['t_s'], plan[f'planned_gain_dbm_target_{j}'], color=PLANNED, ls='--', marker='s',
                markevery=_every(len(plan['t_s'])), label='planned' + (' (slot design points)' if design else ''))
    ax.plot(t, gd, color=ACTUAL, marker='o', markevery=_every(len(t)), label='actual')
    ax.plot(t, thd, color=PALETTE['black'], lw=0.8, label='$\\Theta_{th}$')
    ax.set_xlabel('mission time [s]')
    ax.set_ylabel('received beam-pattern gain [dBm]')
    ax.legend(loc='best', frameon=True, framealpha=0.8)
    tied = fd.note_ints('fig8_tied_targets')
    tie = f'; tied: {", ".join(str(k) for k in tied)}' if len(tied) > 1 else ''
    set_title(ax, _title(fd, f'Gain at target {j}{pos}') +
              f'\nnearest the Fig. 8 point ({FIG8_POINT[0]:g}, {FIG8_POINT[1]:g}) m{tie}')
    return fig


def user_rates(fd: FigureData) -> Any:
    tab = fd.table('user_rates.csv')
    if tab is None or not len(tab['t_s']):
        return None
    t, ur = tab['t_s'], fd.columns('user_rates.csv', 'rate_bps_hz_user_')
    fig, (ax, hm) = plt.subplots(2, 1, figsize=(COLUMN_W, 3.6), sharex=True,
                                 gridspec_kw={'height_ratios': [1.2, 1.0]})
    slot_lines(ax, fd)
    ra, rp = fd.note('actual_avg_rate'), fd.note('planned_avg_rate')
    ax.plot(t, tab['weighted_sum_rate_bps_hz'], color=ACTUAL, marker='o', markevery=_every(len(t)),
            label='actual' + (f', $R_{{ave}}$ = {ra:.2f}' if ra is not None else ''))
    plan = fd.table('user_rates_planned.csv')
    if plan is not None:
        ax.plot(plan['t_s'], plan['planned_weighted_sum_rate_bps_hz'], color=PLANNED, ls='--', marker='s',
                markevery=_every(len(plan['t_s'])),
                label='planned along the plan' + (f', $R_{{ave}}$ = {rp:.2f}' if rp is not None else ''))
    ax.set_ylabel('weighted sum rate\n[bits/s/Hz]')
    ax.legend(loc='lower center', bbox_to_anchor=(0.5, 1.0), ncol=1, frameon=False)   # above: no data hidden
    suptitle(fig, _title(fd, 'Rates'), fontsize=8)
    edges = np.r_[t[0], 0.5 * (t[1:] + t[:-1]), t[-1]] if len(t) > 1 else np.array([t[0], t[0] + 1])
    # rasterized: one image inside the PDF/SVG, not a vector path per cell
    im = hm.pcolormesh(edges, np.arange(ur.shape[1] + 1) - 0.5, ur.T, cmap='viridis', shading='flat',
                       vmin=0.0, rasterized=True)
    hm.set_yticks(range(ur.shape[1]))
    zero = set(fd.note_ints('zero_rate_users'))
    hm.set_yticklabels([f'{k}' + (' (zero)' if k in zero else '') for k in range(ur.shape[1])])
    hm.set_ylabel('user (0-based)')
    hm.grid(False)
    hm.set_xlabel('mission time [s]')
    # one colour bar beside both panels (lower half): their time axes keep the same width
    cb = fig.colorbar(im, ax=[ax, hm], shrink=0.45, anchor=(0.0, 0.0), pad=0.02)
    cb.set_label('rate [bits/s/Hz]')
    return fig


def tracking(fd: FigureData) -> Any:
    tab = fd.table('tracking_error.csv')
    if tab is None or not len(tab['t_s']):
        return None
    t, mm = tab['t_s'], tab['error_mm']
    positive = mm[mm > 0]
    # exact zeros cannot sit on a log axis: they are drawn at a floor a decade below the
    # smallest non-zero error (or 1e-6 mm), and the legend says so
    floor = float(positive.min()) / 10 if positive.size else 1e-6
    fig, ax = plt.subplots(figsize=(COLUMN_W, 2.3))
    slot_lines(ax, fd)
    ax.semilogy(t, np.maximum(mm, floor), color=ACTUAL, marker='o', markevery=_every(len(mm)),
                label='|actual - planned|')
    if (mm <= 0).any():
        ax.axhline(floor, color='0.5', lw=0.6, ls=':', label=f'exact zeros drawn at {floor:.2g} mm')
    ax.set_xlabel('mission time [s]')
    ax.set_ylabel('tracking error [mm]')
    ax.legend(loc='best', frameon=True, framealpha=0.8)
    rms, mx = fd.note('tracking_rms_error_m'), fd.note('tracking_max_error_m')
    stats = f'\nRMS {rms * 1e3:.3g} mm, max {mx * 1e3:.3g} mm' if rms is not None and mx is not None else ''
    set_title(ax, _title(fd, 'Tracking error') + stats)
    return fig


def user_tracks(fd: FigureData) -> Any:
    true = fd.table('user_tracks_true.csv')
    if true is None or not len(true['t_s']):
        return None
    rep = fd.table('user_tracks_reported.csv')
    fig, ax = plt.subplots(figsize=(COLUMN_W, 3.4))
    users = np.unique(true['user']).astype(int)
    colours = [c for k, c in PALETTE.items() if k != 'black']
    for k in users:
        c = colours[k % len(colours)]
        sel = true['user'] == k
        x, y = true['x_m'][sel].copy(), true['y_m'][sel].copy()
        absent = true['present'][sel] < 0.5
        x[absent], y[absent] = np.nan, np.nan      # a gap where the user is out of the service
        ax.plot(x, y, color=c, lw=1.0, label='true' if k == users[0] else None, zorder=3)
        ax.scatter(x[:1], y[:1], marker='^', s=16, color=c, zorder=4)
        ax.annotate(f'u{k}', (true['x_m'][sel][0], true['y_m'][sel][0]), xytext=(2, 2), textcoords='offset points',
                    fontsize=6)
        if rep is not None:
            rs = (rep['user'] == k) & (rep['present'] > 0.5)
            ax.scatter(rep['x_m'][rs], rep['y_m'][rs], marker='.', s=5, color=c, alpha=0.6, lw=0,
                       label='reported' if k == users[0] else None, zorder=2)
    ax.scatter([], [], marker='^', s=16, color='0.4', label='take-off position')
    return _map_axes(fig, ax, fd, 'Users: true tracks and reports')


def user_rates_true(fd: FigureData) -> Any:
    tab = fd.table('user_rates_true.csv')
    if tab is None or not len(tab['t_s']):
        return None
    t, ur = tab['t_s'], fd.columns('user_rates_true.csv', 'rate_bps_hz_user_')
    present = fd.columns('user_rates_true.csv', 'present_user_')
    fig, (ax, per) = plt.subplots(2, 1, figsize=(COLUMN_W, 3.8), sharex=True, gridspec_kw={'height_ratios': [1.0, 1.4]})
    slot_lines(ax, fd)
    slot_lines(per, fd)
    ax.plot(t, tab['weighted_sum_rate_bps_hz'], color=ACTUAL, marker='o', markevery=_every(len(t)),
            label='at the true positions')
    ax.set_ylabel('weighted sum rate\n[bits/s/Hz]')
    ax.legend(loc='best', frameon=True, framealpha=0.8)
    colours = [c for k, c in PALETTE.items() if k != 'black']
    for k in range(ur.shape[1]):
        r = ur[:, k].copy()
        if present.shape[1] == ur.shape[1]:
            r[present[:, k] < 0.5] = np.nan          # out of the service: no rate drawn
        per.plot(t, r, color=colours[k % len(colours)], lw=0.8, label=f'u{k}')
    per.set_ylabel('user rate [bits/s/Hz]')
    per.set_xlabel('mission time [s]')
    per.legend(loc='upper right', ncol=4, fontsize=5, frameon=True, framealpha=0.8)
    suptitle(fig, _title(fd, 'Rates at the true user positions'), fontsize=8)
    return fig


def _beam_map(fd: FigureData) -> Any:
    from .animation import beam_map_drawing, view_of_figure_data
    view = view_of_figure_data(fd)
    return None if view is None else beam_map_drawing(view)


FIGURES: dict[str, Callable[[FigureData], Any]] = {
    'trajectory': trajectory, 'sensing_margin': sensing_margin, 'beam_gain': beam_gain,
    'user_rates': user_rates, 'tracking_error': tracking, 'user_tracks': user_tracks,
    'user_rates_true': user_rates_true, 'beam_map': _beam_map}


# inconsistent data (a hand-edited CSV, a bag whose topics disagree): that figure is skipped
DATA_ERRORS = (ValueError, KeyError, IndexError, StopIteration)


def draw_figures(figdir: Path, style_name: str = 'default', warnings: list[str] | None = None) -> dict[str, Any]:
    """Figure name -> matplotlib Figure (open; the caller closes it) of every figure the CSVs
    in ``figdir`` allow, drawn from them alone; a figure the data cannot make is skipped
    with a line in ``warnings``."""
    fd = FigureData(figdir)
    out: dict[str, Any] = {}
    with style(style_name):
        for name, draw in FIGURES.items():
            before = set(plt.get_fignums())
            try:
                fig = draw(fd)
            except DATA_ERRORS as exc:
                for num in set(plt.get_fignums()) - before:   # the half-drawn figure
                    plt.close(num)
                (warnings if warnings is not None else []).append(
                    f'figure {name} not drawn: {type(exc).__name__}: {exc}')
                continue
            if fig is not None:
                out[name] = fig
    return out


def make_figures(figdir: Path, style_name: str = 'default', animate: bool = True,
                 warnings: list[str] | None = None, into: Path | None = None,
                 formats: tuple[str, ...] = FORMATS) -> list[Path]:
    """Draw every figure from the CSVs in ``figdir`` and write it in ``formats`` (default PNG, PDF
    and SVG; see :func:`figstyle.parse_formats`) (and ``flight.gif`` when ``animate``) into ``into``
    (default ``figdir``); returns the files written."""
    into = figdir if into is None else into
    made: list[Path] = []
    with style(style_name):   # savefig under the same rcParams as the drawing
        for name, fig in draw_figures(figdir, style_name, warnings).items():
            made += save(fig, into / f'{name}.png', formats)
        if animate:
            from .animation import flight_animation, view_of_figure_data
            try:
                view = view_of_figure_data(FigureData(figdir))
                if view is not None:
                    made.append(flight_animation([view], into / 'flight.gif'))
            except DATA_ERRORS as exc:
                (warnings if warnings is not None else []).append(
                    f'flight.gif not drawn: {type(exc).__name__}: {exc}')
    return made
