"""Figures a journal accepts, redrawn from their CSVs alone, on a synthetic mission bag whose
series are known in closed form (tests/helpers/synthetic_bag.py, with beams, a dip of target 2 and
a world: two users moving at constant velocity, one leaving, and their offset reports):

- every figure comes as PNG (300 dpi), PDF and SVG; no PDF embeds a Type 3 font (the PDF's font
  dictionaries read by tests/helpers/pdf_fonts.py; the embedded TrueType programs open with
  fontTools); the heat maps are images inside the SVG, not a path per cell;
- `isac figures OUT --style paper` with the bag (and metrics.json, params.yaml) deleted writes
  every figure again, and the redrawn figures' line and mesh arrays equal those of the analysis
  run and the closed-form series of the bag (the beam map: eq. (12) written in the test);
  without titles;
- the layout: the sensing note covers no point of its curve, the beam map's first panel is the
  worst margin and says so, its legend covers no user, the animation's colour-bar label is
  inside the frame;
- the users' true tracks and reports and the per-user true rate are drawn for a bag with the world
  topics only; an older bag analyses to the figures it always had.
"""
from __future__ import annotations

import io
import math
import shutil
import subprocess

import numpy as np
import pytest

from graph import ISAC, ROOT

import pdf_fonts  # noqa: E402
import synthetic_bag as syn  # noqa: E402
from scene_check import gain_eq12  # noqa: E402

DIP = (2, 5.0, 2.25, 1.8)    # target 2 lowest at t = 5 s: 10 log10(0.2) dB, the worst margin
FIGURES = ('trajectory', 'sensing_margin', 'beam_gain', 'user_rates', 'tracking_error', 'user_tracks',
           'user_rates_true', 'beam_map')
WORLD_FIGURES = ('user_tracks', 'user_rates_true')


def plotted(fig) -> list[tuple]:
    """(axes index, kind, label, array) of every line and mesh: the plotted data, not pixels."""
    from matplotlib.collections import QuadMesh
    out = []
    for i, ax in enumerate(fig.axes):
        for ln in ax.lines:
            out.append((i, 'line', ln.get_label(), np.asarray(ln.get_xydata(), float)))
        for c in ax.collections:
            if isinstance(c, QuadMesh):
                out.append((i, 'mesh', '', np.ma.filled(np.asarray(c.get_array(), float), np.nan)))
        for im in ax.images:
            out.append((i, 'image', '', np.asarray(im.get_array(), float)))
    return out


def inside(box, pts: np.ndarray) -> np.ndarray:
    """Which display points (L, 2) fall in the display box."""
    return (pts[:, 0] >= box.x0) & (pts[:, 0] <= box.x1) & (pts[:, 1] >= box.y0) & (pts[:, 1] <= box.y1)


def line(fig, label: str, ax: int = 0) -> np.ndarray:
    found = [ln for ln in fig.axes[ax].lines if ln.get_label() == label]
    assert len(found) == 1, (label, [ln.get_label() for ln in fig.axes[ax].lines])
    return np.asarray(found[0].get_xydata(), float)


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    """An analysed mission (in-process `isac analyze`), the plotted data of its figures, then
    `isac figures --style paper` with the bag gone."""
    from isac_analysis import analyze, plots
    d = tmp_path_factory.mktemp('figs')
    bag = syn.write_bag(d / 'bag', beams=True, dip=DIP, world=True)
    syn.write_params(d)
    assert analyze.main([str(bag), '--quiet']) == 0
    analysed = plots.draw_figures(d / 'figures')
    before = {name: plotted(fig) for name, fig in analysed.items()}
    for fig in analysed.values():
        plots.plt.close(fig)
    shutil.rmtree(d / 'bag')
    (d / 'metrics.json').unlink()
    (d / 'params.yaml').unlink()
    r = subprocess.run([ISAC, 'figures', str(d), '--style', 'paper', '--into', str(d / 'paper'), '--no-animation'],
                       capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    paper = plots.draw_figures(d / 'figures', 'paper')
    yield d, before, paper
    for fig in paper.values():
        plots.plt.close(fig)


def test_every_figure_png_pdf_svg_with_truetype_fonts_only(run):
    from fontTools.ttLib import TTFont
    from PIL import Image
    d, _before, _paper = run
    assert (d / 'figures' / 'flight.gif').is_file()
    for where in (d / 'figures', d / 'paper'):
        for name in FIGURES:
            png = where / f'{name}.png'
            dpi = Image.open(png).info['dpi']
            assert dpi == pytest.approx((300, 300), abs=0.5), (png, dpi)
            assert b'<svg' in png.with_suffix('.svg').read_bytes()[:2000], png
            fonts = pdf_fonts.fonts(png.with_suffix('.pdf'))
            assert fonts, png   # the figures have text: a PDF without fonts would not be read right
            assert not [f for f in fonts if f['subtype'] == 'Type3'], (png, fonts)
            programs = [f['program'] for f in fonts if f['program'] is not None]
            assert programs and all('glyf' in TTFont(io.BytesIO(p)) for p in programs), png
    # heat maps: one image in the SVG, not a vector path per cell (user_rates has 2 x 401 cells)
    for name in ('user_rates', 'beam_map'):
        svg = (d / 'figures' / f'{name}.svg').read_text()
        assert '<image' in svg and svg.count('<path') < 400, (name, svg.count('<path'))
    # widths: one column (3.5 in), the beam map two (7.16 in), at 300 dpi
    assert Image.open(d / 'paper' / 'trajectory.png').size[0] == pytest.approx(3.5 * 300, abs=2)
    assert Image.open(d / 'paper' / 'beam_map.png').size[0] == pytest.approx(7.16 * 300, abs=2)


def test_redrawn_from_csvs_alone_with_the_same_data(run):
    d, before, paper = run
    assert set(before) == set(paper) == set(FIGURES)
    for name in FIGURES:
        a, b = before[name], plotted(paper[name])
        assert [x[:3] for x in a] == [x[:3] for x in b], name
        for (i, kind, label, xa), (_, _, _, xb) in zip(a, b):
            np.testing.assert_array_equal(xa, xb, err_msg=f'{name} axes {i} {kind} {label}')
    # the titles are gone (the beam map keeps its panel labels, left-aligned)
    for name, fig in paper.items():
        assert fig._suptitle is None, name
        assert all(ax.get_title() == '' for ax in fig.axes), name


def test_redrawn_data_is_the_bag_series(run):
    _d, _before, fig = run
    to = np.round(np.arange(0, 2001) * 0.01, 10)     # odometry (mission time; plan start t0 = 1 s)
    np.testing.assert_allclose(line(fig['trajectory'], 'actual'), syn.actual(to)[0], rtol=1e-9)
    np.testing.assert_allclose(line(fig['trajectory'], 'planned'), syn.planned(np.linspace(0, syn.T, 2001)),
                               rtol=1e-9)
    e = line(fig['tracking_error'], '|actual - planned|')
    np.testing.assert_allclose(e[:, 1], (syn.D0 + syn.D1 * np.sin(4 * math.pi * e[:, 0] / syn.T)) * 1e3, rtol=1e-6)
    tr = np.round(np.arange(0, 401) * 0.05, 10)      # rates and gains
    g = np.c_[syn.TH * (1 + 0.5 * np.sin(2 * math.pi * tr / syn.T)), np.full_like(tr, 2 * syn.TH),
              syn.TH * (2 - DIP[3] * np.maximum(0.0, 1 - np.abs(tr - DIP[1]) / DIP[2]))]
    worst = line(fig['sensing_margin'], 'worst, actual')
    np.testing.assert_allclose(worst, np.c_[tr, 10 * np.log10(g.min(axis=1) / syn.TH)], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(line(fig['beam_gain'], 'actual'), np.c_[tr, 10 * np.log10(g[:, 0] * 1e3)], rtol=1e-9)
    rates = fig['user_rates']
    mesh = [x for x in plotted(rates) if x[1] == 'mesh' and x[0] == 1]   # the heat map (not the colour bar)
    assert len(mesh) == 1
    np.testing.assert_allclose(mesh[0][3].reshape(2, -1), np.tile(2.0 + tr / syn.T, (2, 1)), rtol=1e-9)
    # beam map: each panel is eq. (12) with its slot's beams (the scenario's equal slots) at the
    # flown position of its instant; panel (a) at the worst margin (t = 5 s)
    bmap = fig['beam_map']
    labels = [ax.get_title(loc='left') for ax in bmap.axes if ax.get_visible() and ax.get_title(loc='left')]
    assert labels[0].startswith('(a) worst margin: t =  5.00 s') and '-7.0 dB' in labels[0], labels
    assert len(labels) == 4 and not any('worst' in s for s in labels[1:]), labels
    # the instants: the worst margin, early in slot 0 (half a 0.5 s frame step), T/3, 2T/3
    for ax, label, t in zip(bmap.axes, labels, (DIP[1], 0.25, syn.T / 3, 2 * syn.T / 3)):
        assert f't = {t:5.2f} s' in label
        q = np.asarray(ax.collections[0].get_coordinates())          # cell edges (ny+1, nx+1, 2)
        centres = 0.25 * (q[:-1, :-1] + q[1:, :-1] + q[:-1, 1:] + q[1:, 1:]).reshape(-1, 2)
        xy = np.array([np.interp(t, to, syn.actual(to)[0][:, k]) for k in (0, 1)])
        w, gd = syn.synthetic_beams(min(int(t // (syn.T / len(syn.SLOTS))), len(syn.SLOTS) - 1))
        want = 10 * np.log10(gain_eq12((*xy, syn.ALTITUDE), w, gd, centres) * 1e3)
        got = np.ma.filled(np.asarray(ax.collections[0].get_array(), float), np.nan).ravel()
        np.testing.assert_allclose(got, want, rtol=1e-6, err_msg=label)


def test_user_tracks_and_true_rates_are_the_bag_world(run):
    d, _before, fig = run
    tracks = fig['user_tracks']
    ax = tracks.axes[0]
    assert [ln.get_label() for ln in ax.lines][:1] == ['true'] and len(ax.lines) == 2   # a true track per user
    t = np.round(np.arange(0, 201) * 0.1, 10)
    for m, ln in enumerate(ax.lines):
        xy = np.asarray(ln.get_xydata(), float)
        ref = syn.USERS0[m] + syn.WORLD_V[m] * t[:, None]
        if m == 1:                                 # absent from WORLD_LEAVE_S on: not drawn
            ref[t >= syn.WORLD_LEAVE_S - 1e-9] = np.nan
        np.testing.assert_allclose(xy, ref, rtol=1e-9, atol=1e-9)
    # the reports: every present one, at the truth REPORT_LATENCY_S before receipt plus its offset
    from matplotlib.collections import PathCollection
    dots = [c for c in ax.collections if isinstance(c, PathCollection) and len(c.get_offsets()) > 1]
    assert len(dots) == 2
    rx = np.round(np.arange(0, 41) * syn.REPORT_PERIOD_S, 10)
    for m, c in enumerate(dots):
        keep = [True if m == 0 else syn.true_users(max(r - syn.REPORT_LATENCY_S, 0.0))[1][1] for r in rx]
        ref = np.array([syn.true_users(max(r - syn.REPORT_LATENCY_S, 0.0))[0][m] + syn.REPORT_OFFSET[m]
                        for r, k in zip(rx, keep) if k])
        np.testing.assert_allclose(np.asarray(c.get_offsets(), float), ref, rtol=1e-9)
    # per-user true rates: the CSV's columns, user 1 not drawn once it left
    from isac_analysis.figure_data import FigureData
    fd = FigureData(d / 'figures')
    tab = fd.table('user_rates_true.csv')
    lines = [ln for ln in fig['user_rates_true'].axes[1].lines if not ln.get_label().startswith('_')]   # not slots
    assert [ln.get_label() for ln in lines] == ['u0', 'u1']
    for m, ln in enumerate(lines):
        y = np.asarray(ln.get_ydata(), float)
        ref = tab[f'rate_bps_hz_user_{m}'].copy()
        ref[tab[f'present_user_{m}'] < 0.5] = np.nan
        np.testing.assert_array_equal(np.asarray(ln.get_xdata(), float), tab['t_s'])
        np.testing.assert_allclose(y, ref, rtol=1e-12)
    y1 = np.asarray(lines[1].get_ydata(), float)
    assert np.isnan(y1[tab['t_s'] >= syn.WORLD_LEAVE_S + 1e-6]).all() and np.isfinite(y1[tab['t_s'] < 11.0]).all()
    assert np.isfinite(np.asarray(lines[0].get_ydata(), float)).all()


def test_a_bag_without_the_world_draws_the_figures_it_always_had(tmp_path):
    from isac_analysis import analyze, plots
    bag = syn.write_bag(tmp_path / 'bag', beams=True, dip=DIP)
    syn.write_params(tmp_path)
    assert analyze.main([str(bag), '--quiet', '--figure-formats', 'png']) == 0
    figs = plots.draw_figures(tmp_path / 'figures')
    try:
        assert set(figs) == set(FIGURES) - set(WORLD_FIGURES)
        assert not [p for p in (tmp_path / 'figures').glob('user_tracks*')]
    finally:
        for f in figs.values():
            plots.plt.close(f)


def test_layout_nothing_hidden(run):
    from isac_analysis import animation, plots
    from isac_analysis.figure_data import FigureData
    d, _before, fig = run
    # the sensing note covers none of its curve's points
    sens = fig['sensing_margin']
    r = sens.canvas.get_renderer()
    sens.draw(r)
    ax = sens.axes[0]
    note = next(t for t in ax.texts if t.get_gid() == 'worst-note')
    box = note.get_bbox_patch().get_window_extent(r)
    curve = next(ln for ln in ax.lines if ln.get_gid() == 'worst-actual')
    pts = ax.transData.transform(curve.get_xydata())
    assert not inside(box, pts).any()
    assert box.y1 < ax.transData.transform((0.0, float(np.nanmin(curve.get_ydata()))))[1]   # below its minimum
    # the beam map's legend covers no user (nor any target)
    bmap = fig['beam_map']
    r = bmap.canvas.get_renderer()
    bmap.draw(r)
    legend = bmap.legends[0].get_window_extent(r)
    for ax in bmap.axes:
        for c in ax.collections[1:]:   # users, targets, start, goal (the first is the gain map)
            assert not inside(legend, ax.transData.transform(c.get_offsets())).any()
    # the animation's colour-bar label lies inside its frame
    view = animation.view_of_figure_data(FigureData(d / 'figures'))
    anim, _panels, cb = animation.animation_figure([view], 0.25)
    r = anim.canvas.get_renderer()
    label = cb.ax.yaxis.label.get_window_extent(r)
    frame = anim.bbox
    assert frame.x0 <= label.x0 and label.x1 <= frame.x1 and frame.y0 <= label.y0 and label.y1 <= frame.y1
    plots.plt.close(anim)


def test_figures_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    from isac_analysis import figures
    for args in ([str(tmp_path / 'missing')], [str(tmp_path)], [str(tmp_path), '--style', 'poster']):
        try:
            code = figures.main(args)
        except SystemExit as exc:   # argparse's usage error
            code = exc.code
        err = capsys.readouterr().err
        assert code == 2, (args, err)
        assert err.strip().splitlines()[-1].startswith('isac figures: error:'), err
