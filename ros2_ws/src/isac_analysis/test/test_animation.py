"""Beam-pattern map and flight animation (isac_analysis.beam_map / animation) on a synthetic flight:
the map at time t is eq. (12) with that slot's beams at the flown position (recomputed here
from the formula), frames cover every slot and differ, targets turn red when their recorded
gain is below the threshold, the figure is not blank."""
from __future__ import annotations

import math

import numpy as np
import pytest

from isac_common.scenario import load_scenario


def gain_eq12(uav_xy, z, w, gd, points, alpha=2.0):
    """eq. (12) from the formula: b_n = exp(i pi n z/d), Theta = b^H (sum w w^H + G_d) b / d^alpha."""
    pts = np.asarray(points, float).reshape(-1, 2)
    d = np.sqrt(np.sum((pts - np.asarray(uav_xy)[None, :2]) ** 2, axis=1) + z * z)
    b = np.exp(1j * np.pi * np.outer(z / d, np.arange(w.shape[1])))
    s = sum(np.outer(w[m], w[m].conj()) for m in range(w.shape[0])) + gd
    return np.real(np.einsum('kn,nl,kl->k', b.conj(), s, b)) / d ** alpha


@pytest.fixture(scope='module')
def view():
    from isac_analysis import animation as an
    from isac_analysis import beam_map as bm
    scn = load_scenario('quick')
    rng = np.random.default_rng(11)
    beams = {}
    for k in range(scn.num_slots):
        w = (rng.normal(size=(scn.num_users, scn.num_antennas)) + 1j * rng.normal(size=(scn.num_users, scn.num_antennas)))
        a = rng.normal(size=(scn.num_antennas,) * 2) + 1j * rng.normal(size=(scn.num_antennas,) * 2)
        gd = a @ a.conj().T
        c = scn.p_max_w / (np.sum(np.abs(w) ** 2) + np.trace(gd).real)
        beams[k] = (w * math.sqrt(c), gd * c)
    t = np.linspace(0.0, scn.horizon_s, 1001)
    pos = np.column_stack([450.0 + 10.0 * t, 525.0 + 3.0 * t, np.full_like(t, scn.altitude)])
    th = np.tile(scn.gain_thresholds_w, (len(t), 1))
    gains = 2.0 * th
    gains[(t > 4.0) & (t < 6.0), 3] = 0.5 * th[0, 3]          # target 3 below threshold on (4, 6) s
    v = an.FlightView(label='P9', scn=scn, grid=bm.scenario_grid(scn), beams=beams, t_odo=t, pos_odo=pos,
                      t_gain=t, gains=gains, thresholds=th, plan_xy=pos[:, :2])
    return v


def test_map_is_eq12_with_the_slot_beams_at_the_flown_position(view):
    for t in (0.25, 3.7, 9.9):
        k = int(t // view.scn.slot_duration_s)
        xy = view.uav_at(t)
        assert xy == pytest.approx([450.0 + 10.0 * t, 525.0 + 3.0 * t])
        want = 10 * np.log10(gain_eq12(xy, view.scn.altitude, *view.beams[k], view.grid.points) * 1e3)
        assert view.gain_map_dbm(t).ravel() == pytest.approx(want, rel=1e-9)


def test_frames_cover_every_slot():
    from isac_analysis import animation as an
    from isac_common.simtime import slot_of
    for horizon, slots in ((10.0, 10), (30.0, 60), (7.0, 3)):
        times = an.frame_times(horizon, horizon / slots)
        assert {slot_of(t, horizon / slots, slots) for t in times} == set(range(slots))
        assert np.all(np.diff(times) > 0) and times[0] > 0 and times[-1] < horizon


def test_animation_frames_differ_and_targets_turn_red(view, tmp_path):
    from PIL import Image, ImageSequence

    from isac_analysis import animation as an
    times = an.frame_times(view.horizon_s, view.scn.slot_duration_s)
    path = an.flight_animation([view], tmp_path / 'flight.gif')
    frames = [np.asarray(f.convert('RGB'), dtype=int) for f in ImageSequence.Iterator(Image.open(path))]
    assert len(frames) == len(times) >= view.scn.num_slots
    assert min(np.abs(a - b).sum() for a, b in zip(frames, frames[1:])) > 0
    # the panel's target colours at a time inside the violation and outside it
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots()
    panel = an._Panel(ax, view, an.bm.GAIN_RANGE_DBM)
    panel.draw(5.0)
    colours = panel.targets.get_facecolors()
    assert [j for j, c in enumerate(colours) if c[0] > 0.5 and c[1] < 0.5] == [3]
    panel.draw(7.0)
    assert not [j for j, c in enumerate(panel.targets.get_facecolors()) if c[0] > 0.5 and c[1] < 0.5]
    plt.close(fig)


def test_beam_map_figure_is_not_blank(view, tmp_path):
    from PIL import Image

    from isac_analysis import animation as an
    path = an.beam_map_figure(view, tmp_path / 'beam_map.png')
    png = np.asarray(Image.open(path).convert('RGB'), dtype=int)
    assert png.std() > 20 and len(np.unique(png.reshape(-1, 3), axis=0)) > 200
    times = an.chosen_times(view)
    assert len(times) == 4 and times[0] == pytest.approx(4.0 + 0.001, abs=0.02)   # the worst margin first
    assert path.with_suffix('.pdf').is_file() and path.with_suffix('.svg').is_file()
