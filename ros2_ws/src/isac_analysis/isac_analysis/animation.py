"""Beam-pattern maps and flight animations of recorded missions (matplotlib, Agg).

- ``beam_map`` (``isac analyze``, PNG/PDF/SVG two columns wide): the received beam-pattern gain
  (eq. 12) over the ground at the sample of the worst gain margin (panel (a), named so) and at
  the start, a third and two thirds of the horizon, each with the threshold contour, users,
  targets (green at or above Theta_th, red below: the recorded gains of that instant), the
  planned path, the flown path so far and the UAV; the legend below the panels.
- ``flight.gif`` (``isac analyze``): the same map as an animation, at least one frame per slot
  (frames every min(slot, 0.5 s) of mission time, drawn at the middle of each step), the
  beam pattern following the UAV.
- ``flight_compare.gif`` (``isac compare``): the runs' animations side by side, frame by frame
  at the same mission times.
Colour scales are fixed (:mod:`isac_analysis.beam_map`): the same in every frame, run and in
the RViz/Foxglove markers. A mission's maps are computed from its CSVs alone
(:func:`view_of_figure_data`: the scenario, the beams in force -- ``/isac/beamforming``, else
the plan's -- and the odometry, as :mod:`isac_analysis.figure_data` wrote them); ``isac compare``
builds its views from the bags (:func:`view_of_mission`). Drawn in the figures' style
(:mod:`isac_analysis.plots`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use('Agg')  # headless: set before pyplot is imported
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.animation import PillowWriter  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402

from isac_common.scenario import Scenario  # noqa: E402
from isac_common.simtime import slot_of  # noqa: E402
from isac_common.units import w_to_dbm  # noqa: E402

from . import beam_map as bm  # noqa: E402
from .figure_data import FigureData  # noqa: E402
from .metrics import MissionData, mission_time  # noqa: E402
from .figstyle import TWO_COLUMN_W, save, style, suptitle  # noqa: E402

MAX_FRAME_STEP_S = 0.5
GIF_FPS = 4
GIF_DPI = 80


@dataclass
class FlightView:
    """One recorded flight as arrays on mission time (s from plan start)."""

    label: str
    scn: Scenario
    grid: bm.GroundGrid
    beams: dict[int, tuple[np.ndarray, np.ndarray]]
    t_odo: np.ndarray
    pos_odo: np.ndarray                     # (L, 3)
    t_gain: np.ndarray | None = None
    gains: np.ndarray | None = None         # (L, J) [W]
    thresholds: np.ndarray | None = None    # (L, J) [W]
    t_rate: np.ndarray | None = None
    user_rates: np.ndarray | None = None    # (L, M)
    plan_xy: np.ndarray | None = None       # (K, 2)

    @property
    def horizon_s(self) -> float:
        return float(self.scn.horizon_s)

    def slot_at(self, t: float) -> int:
        return slot_of(t, self.scn.slot_duration_s, self.scn.num_slots)

    def uav_at(self, t: float) -> np.ndarray:
        """Flown (x, y) at ``t``, linear between odometry samples (held at the ends)."""
        return np.array([np.interp(t, self.t_odo, self.pos_odo[:, k]) for k in (0, 1)])

    def gain_map_dbm(self, t: float) -> np.ndarray | None:
        """Gain over the grid [dBm] with the UAV at ``t`` and the beams of its slot."""
        beams = self.beams.get(self.slot_at(t))
        if beams is None:
            return None
        return bm.grid_gains_dbm(self.scn, self.grid, self.uav_at(t), *beams)

    @staticmethod
    def _last(ts: np.ndarray | None, t: float) -> int | None:
        if ts is None or not len(ts):
            return None
        return int(max(0, np.searchsorted(ts, t, side='right') - 1))

    def target_state(self, t: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(gains, thresholds) [W] of the last recorded sample at or before ``t``."""
        i = self._last(self.t_gain, t)
        return None if i is None else (self.gains[i], self.thresholds[i])

    def rates_at(self, t: float) -> np.ndarray | None:
        i = self._last(self.t_rate, t)
        return None if i is None else self.user_rates[i]

    def worst_margin_time(self) -> float | None:
        if self.gains is None or not len(self.gains):
            return None
        margin = np.min(10.0 * np.log10(np.maximum(self.gains, 1e-300) / np.maximum(self.thresholds, 1e-300)), axis=1)
        return float(self.t_gain[int(np.argmin(margin))])


def view_of_mission(data: MissionData, metrics: dict[str, Any],
                    beams_in_force: dict[int, tuple[np.ndarray, np.ndarray]] | None = None,
                    label: str | None = None) -> FlightView | None:
    """The flight of an analysed bag, or None without scenario, odometry or beams."""
    if data.scenario is None or data.odometry is None or len(data.odometry) < 2:
        return None
    scn = bm.scenario_from_mission(data.scenario)
    shape = (scn.num_users, scn.num_antennas)
    beams = {k: (w, gd) for k, (w, gd) in bm.beams_of_mission(data, beams_in_force).items()
             if np.shape(w) == shape and np.shape(gd) == (shape[1], shape[1])}   # others: not these beams
    if not beams:
        return None
    t0 = float(metrics['time_alignment']['plan_start_sim_time_s'])

    def sort(series: Any, *keys: str) -> tuple:
        return _by_time(mission_time(series.stamp_s, t0), *(series.values[k] for k in keys))

    t_odo, pos = sort(data.odometry, 'position')
    view = FlightView(label=label or str(metrics.get('scheme') or ''), scn=scn, grid=bm.scenario_grid(scn),
                      beams=beams, t_odo=t_odo, pos_odo=pos)
    if data.gains is not None and len(data.gains):
        view.t_gain, view.gains, view.thresholds = sort(data.gains, 'gains', 'thresholds')
    if data.rates is not None and len(data.rates):
        view.t_rate, view.user_rates = sort(data.rates, 'user_rates')
    if data.waypoints is not None and len(data.waypoints['position']):
        view.plan_xy = np.asarray(data.waypoints['position'])[:, :2]
    return view


def _by_time(t: np.ndarray, *arrays: Any) -> tuple:
    order = np.argsort(t, kind='stable')
    return (np.asarray(t)[order],) + tuple(np.asarray(a)[order] for a in arrays)


def view_of_figure_data(fd: FigureData) -> FlightView | None:
    """The flight of a mission from its figure CSVs alone (:mod:`isac_analysis.figure_data`),
    or None without scenario, odometry or beams."""
    d, flown = fd.scenario(), fd.table('trajectory_actual.csv')
    if d is None or flown is None or len(flown['t_s']) < 2:
        return None
    scn = bm.scenario_from_mission(d)
    beams = fd.beams()
    if not beams:
        return None
    t_odo, pos = _by_time(flown['t_s'], np.column_stack([flown['x_m'], flown['y_m'], flown['z_m']]))
    view = FlightView(label=fd.notes.get('scheme', ''), scn=scn, grid=bm.scenario_grid(scn), beams=beams,
                      t_odo=t_odo, pos_odo=pos)
    tg = fd.table('beam_map_targets.csv')
    if tg is not None and len(tg['t_s']):
        view.t_gain, view.gains, view.thresholds = _by_time(
            tg['t_s'], fd.columns('beam_map_targets.csv', 'gain_w_target_'),
            fd.columns('beam_map_targets.csv', 'threshold_w_target_'))
    rates = fd.table('user_rates.csv')
    if rates is not None and len(rates['t_s']):
        view.t_rate, view.user_rates = _by_time(rates['t_s'], fd.columns('user_rates.csv', 'rate_bps_hz_user_'))
    plan = fd.table('trajectory_planned.csv')
    if plan is not None and len(plan['x_m']):
        view.plan_xy = np.column_stack([plan['x_m'], plan['y_m']])
    return view


def frame_times(horizon_s: float, slot_s: float, max_step_s: float = MAX_FRAME_STEP_S) -> np.ndarray:
    """Mission times of the frames: steps of min(slot, max_step) over [0, T], each frame in the
    middle of its step, so every slot holds at least one frame."""
    step = min(slot_s, max_step_s)
    n = max(1, int(math.ceil(horizon_s / step - 1e-9)))
    return (np.arange(n) + 0.5) * step


def chosen_times(view: FlightView) -> list[float]:
    """The beam-map figure's instants: the worst gain margin first (when recorded), then early in
    slot 0, T/3 and 2T/3 (the end of the flight instead of a time too close to the worst)."""
    T, first = view.horizon_s, 0.5 * min(view.scn.slot_duration_s, MAX_FRAME_STEP_S)
    times = [first, T / 3.0, 2.0 * T / 3.0]
    worst = view.worst_margin_time()
    if worst is None or not 0.0 <= worst <= T:
        return times + [T - first]
    near = int(np.argmin([abs(worst - t) for t in times]))
    if abs(worst - times[near]) <= first:
        times[near] = T - first
    return [worst] + times


class _Panel:
    """One map axis whose artists are updated in place from frame to frame."""

    def __init__(self, ax: Any, view: FlightView, gain_range: tuple[float, float], animated: bool = False) -> None:
        self.ax, self.view, self.animated = ax, view, animated
        g, scn = view.grid, view.scn
        self.th_dbm = bm.threshold_dbm(scn)
        self.norm = Normalize(*gain_range, clip=True)
        self.mesh = ax.pcolormesh(*_edges(g), np.full(g.shape, np.nan), cmap=bm.GAIN_CMAP, norm=self.norm,
                                  shading='flat', rasterized=True)   # one image in PDF/SVG, not a path per cell
        self.contour: Any = None
        self.overlay: list[Any] = []    # static artists above the map (redrawn over it when blitting)
        if view.plan_xy is not None:
            self.overlay += ax.plot(view.plan_xy[:, 0], view.plan_xy[:, 1], '--', color='white', lw=1.2,
                                    label='planned')
        self.flown, = ax.plot([], [], '-', color='tab:orange', lw=1.6, label='flown')
        self.users = ax.scatter(scn.users[:, 0], scn.users[:, 1], c=np.zeros(scn.num_users), cmap=bm.RATE_CMAP,
                                norm=Normalize(*bm.RATE_RANGE), marker='^', s=40, edgecolors='k', zorder=4,
                                label='users (rate)')
        self.targets = ax.scatter(scn.targets[:, 0], scn.targets[:, 1], marker='s', s=14, edgecolors='k',
                                  linewidths=0.4, facecolors=[bm.GREEN] * scn.num_targets, zorder=4,
                                  label='targets')
        self.overlay.append(ax.scatter(*scn.start, marker='o', s=30, color='white', edgecolors='k', zorder=4))
        self.overlay.append(ax.scatter(*scn.goal, marker='*', s=70, color='white', edgecolors='k', zorder=4))
        self.uav, = ax.plot([], [], 'o', ms=6, mfc='tab:red', mec='white', zorder=5, label='UAV')
        ax.grid(False)
        x0, x1, y0, y1 = g.extent
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect('equal')
        ax.set_xlabel('x [m]')
        ax.set_ylabel('y [m]')
        for a in self._moving():
            a.set_animated(animated)

    def _moving(self) -> list[Any]:
        """The artists that change from frame to frame (drawn over a cached background)."""
        return [self.mesh] + ([self.contour] if self.contour is not None else []) + self.overlay + \
            [self.flown, self.users, self.targets, self.uav, self.ax.title]

    def add_legend(self) -> None:
        """The legend below the panels (outside every map: it hides no user or target)."""
        handles, labels = self.ax.get_legend_handles_labels()
        self.ax.figure.legend(handles, labels, loc='outside lower center', ncol=len(labels), frameon=True,
                              facecolor='0.8', edgecolor='none')   # grey: the white planned path shows

    def blit(self) -> None:
        for a in self._moving():
            self.ax.draw_artist(a)

    def draw(self, t: float) -> None:
        v = self.view
        t = min(max(t, 0.0), v.horizon_s)
        dbm = v.gain_map_dbm(t)
        if self.contour is not None:
            self.contour.remove()
            self.contour = None
        if dbm is not None:
            self.mesh.set_array(dbm.ravel())
            if np.nanmin(dbm) < self.th_dbm < np.nanmax(dbm):
                self.contour = self.ax.contour(v.grid.xs, v.grid.ys, dbm, levels=[self.th_dbm], colors='white',
                                               linewidths=1.0)
                self.contour.set_animated(self.animated)
        p = v.uav_at(t)
        self.uav.set_data([p[0]], [p[1]])
        k = int(np.searchsorted(v.t_odo, t, side='right'))
        self.flown.set_data(np.r_[v.pos_odo[:k, 0], p[0]], np.r_[v.pos_odo[:k, 1], p[1]])
        rates = v.rates_at(t)
        if rates is not None and len(rates) == v.scn.num_users:
            self.users.set_array(np.asarray(rates, float))
        state = v.target_state(t)
        margin = ''
        if state is not None and len(state[0]) == v.scn.num_targets:
            gains, th = state
            self.targets.set_facecolors(bm.margin_colours(gains, th))
            margin = f', min margin {np.min(10 * np.log10(np.maximum(gains, 1e-300) / th)):+.1f} dB'
        self.ax.set_title(f'{v.label + ": " if v.label else ""}t = {t:5.2f} s, slot {v.slot_at(t)}{margin}')


def _edges(g: bm.GroundGrid) -> tuple[np.ndarray, np.ndarray]:
    h = 0.5 * g.cell_m
    return np.r_[g.xs - h, g.xs[-1] + h], np.r_[g.ys - h, g.ys[-1] + h]


def _colourbar(fig: Any, panels: Sequence[_Panel], axes: Any) -> Any:
    th = panels[0].th_dbm
    cb = fig.colorbar(panels[0].mesh, ax=axes, shrink=0.85,
                      label=f'beam-pattern gain (12) [dBm]; red: $\\Theta_{{th}}$ = {th:.0f} dBm')
    cb.ax.axhline(th, color='red', lw=2)
    return cb


def beam_map_drawing(view: FlightView, times: Sequence[float] | None = None,
                     gain_range: tuple[float, float] = bm.GAIN_RANGE_DBM) -> Any:
    """The beam-pattern map at ``times`` (default :func:`chosen_times`: the worst margin first,
    named in its panel label), one panel each, two columns wide; returns the open Figure."""
    times = list(times if times is not None else chosen_times(view))
    worst = view.worst_margin_time()
    cols = 2 if len(times) > 1 else 1
    rows = int(math.ceil(len(times) / cols))
    with style():
        fig, axes = plt.subplots(rows, cols, figsize=(TWO_COLUMN_W, 0.45 * TWO_COLUMN_W * rows + 0.5),
                                 squeeze=False)
        panels = []
        for n, (ax, t) in enumerate(zip(axes.ravel(), times)):
            panel = _Panel(ax, view, gain_range)
            panel.draw(float(t))
            # the panel label says which instant it shows (kept without titles: it is not a title)
            text = ax.get_title().split(': ', 1)[-1] if view.label else ax.get_title()
            ax.set_title('')
            ax.set_title(f'({chr(97 + n)}) ' + ('worst margin: ' if worst is not None and t == worst else '') + text,
                         loc='left', fontsize=7)
            panels.append(panel)
        for ax in axes.ravel()[len(times):]:
            ax.set_visible(False)
        panels[0].add_legend()
        _colourbar(fig, panels, axes.ravel().tolist())
        suptitle(fig, f'Beam pattern on the ground{" (" + view.label + ")" if view.label else ""}: '
                      f'gain with the beams in force (white: threshold contour)')
    return fig


def beam_map_figure(view: FlightView, path: Path, times: Sequence[float] | None = None,
                    gain_range: tuple[float, float] = bm.GAIN_RANGE_DBM) -> Path:
    """:func:`beam_map_drawing` written as ``path`` (.png) with its .pdf and .svg; returns the PNG."""
    with style():
        return save(beam_map_drawing(view, times, gain_range), path)[0]


class _BlitPillowWriter(PillowWriter):
    """matplotlib's GIF writer, grabbing the canvas as the caller blitted it: only the moving
    artists are redrawn per frame over a cached background (a full redraw of the axes, ticks and
    colour bar costs ~10x more and the frames are the same)."""

    def grab_frame(self, **savefig_kwargs: Any) -> None:
        from PIL import Image
        w, h = self.fig.canvas.get_width_height()
        im = Image.frombuffer('RGBA', (w, h), bytes(self.fig.canvas.buffer_rgba()), 'raw', 'RGBA', 0, 1)
        # a fast octree palette per frame (Pillow's default median cut at save is ~10x slower)
        self._frames.append(im.convert('RGB').quantize(colors=256, method=Image.Quantize.FASTOCTREE))


def animation_figure(views: Sequence[FlightView], t_first: float,
                     gain_range: tuple[float, float] = bm.GAIN_RANGE_DBM, dpi: int = GIF_DPI) -> tuple[Any, list, Any]:
    """The animation's figure, laid out and drawn once without its moving artists (the cached
    background of every frame): (figure, panels, colour bar)."""
    with style():   # constrained layout: the colour bar's label and the legend inside the frame
        fig, axes = plt.subplots(1, len(views), figsize=(4.6 * len(views) + 1.2, 5.0), squeeze=False, dpi=dpi)
        panels = [_Panel(ax, v, gain_range, animated=True) for ax, v in zip(axes[0], views)]
        for panel in panels:
            panel.draw(t_first)             # a title to lay out around
        panels[0].add_legend()
        cb = _colourbar(fig, panels, axes[0].tolist())
        fig.canvas.draw()                   # everything that does not move, once (and the layout)
        fig.set_layout_engine('none')       # frozen: the moving titles must not move the axes
    return fig, panels, cb


def flight_animation(views: Sequence[FlightView], path: Path, times: Sequence[float] | None = None,
                     gain_range: tuple[float, float] = bm.GAIN_RANGE_DBM, fps: int = GIF_FPS,
                     dpi: int = GIF_DPI) -> Path:
    """A GIF of the flights side by side (one panel per view) at the same mission times
    (default :func:`frame_times` of the longest horizon and shortest slot)."""
    if not views:
        raise ValueError('no flight to animate')
    if times is None:
        times = frame_times(max(v.horizon_s for v in views), min(v.scn.slot_duration_s for v in views))
    fig, panels, _cb = animation_figure(views, float(times[0]), gain_range, dpi)
    path.parent.mkdir(parents=True, exist_ok=True)
    canvas = fig.canvas
    background = canvas.copy_from_bbox(fig.bbox)
    writer = _BlitPillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi):
        for t in times:
            canvas.restore_region(background)
            for panel in panels:
                panel.draw(float(t))
                panel.blit()
            writer.grab_frame()
    plt.close(fig)
    return path


# --------------------------------------------------------------------------- hooks
def compare_figures(runs: Sequence[tuple[Path, MissionData, dict[str, Any]]], outdir: Path) -> list[Path]:
    """``isac compare``: flight_compare.gif, the runs (bag, data, metrics) side by side (those
    that can be drawn), at the same mission times."""
    views = [v for v in (view_of_mission(d, m, bm.read_beams_in_force(b)) for b, d, m in runs) if v is not None]
    return [flight_animation(views, outdir / 'flight_compare.gif')] if views else []
