"""Independent checks of /isac/markers scenes (paper eq. 12 written here, not
isac_beamformer.channel; colours from matplotlib's colormap over the documented range), shared by
the markers tests and the quick mission's bag tests."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

MAP_TOL = 0.02          # colour channels: one step of a 256-entry colormap is ~0.005-0.01


# --------------------------------------------------------------------------- independent maths
def gain_eq12(uav_xyz, w, gd, points, alpha=2.0):
    """Received beam-pattern gain (paper eq. 12) at ground points (K, 2) [W], written here from
    the formula: b_n = exp(i pi n z/d) (vertical half-wavelength ULA), S = sum_m w_m w_m^H + G_d,
    Theta = b^H S b / d^alpha."""
    x, y, z = uav_xyz
    pts = np.asarray(points, float).reshape(-1, 2)
    d = np.sqrt((pts[:, 0] - x) ** 2 + (pts[:, 1] - y) ** 2 + z * z)
    n = np.arange(w.shape[1])
    b = np.exp(1j * np.pi * np.outer(z / d, n))                  # (K, N)
    s = sum(np.outer(w[m], w[m].conj()) for m in range(w.shape[0])) + gd
    return np.real(np.einsum('kn,nl,kl->k', b.conj(), s, b)) / d ** alpha


def viridis(dbm, lo, hi):
    import matplotlib
    return matplotlib.colormaps['viridis'](np.clip((np.asarray(dbm) - lo) / (hi - lo), 0, 1))


def random_beams(rng, m, n, power=0.5):
    w = rng.normal(size=(m, n)) + 1j * rng.normal(size=(m, n))
    a = rng.normal(size=(n, n)) + 1j * rng.normal(size=(n, n))
    gd = a @ a.conj().T
    scale = power / (np.sum(np.abs(w) ** 2) + np.trace(gd).real)
    return w * math.sqrt(scale), gd * scale


def by_ns(array):
    out = {}
    for m in array.markers:
        out.setdefault(m.ns, {})[m.id] = m
    return out


def rgba(c):
    return np.array([c.r, c.g, c.b, c.a])


# --------------------------------------------------------------------------- pure builder


def decode(bag: Path, topics_wanted):
    from mcap_ros2.reader import read_ros2_messages
    (mcap,) = list(bag.glob('*.mcap'))
    out = {}
    for m in read_ros2_messages(str(mcap), topics=list(topics_wanted)):
        out.setdefault(m.channel.topic, []).append(m.ros_msg)
    return out


def check_mission_scenes(mission: Path) -> None:
    """The bag's /isac/markers against the bag's own scenario, gains and beams (mcap_ros2)."""
    from isac_analysis import beam_map as bm
    from isac_common import topics
    from isac_common.simtime import plan_time, slot_of
    q = topics.qualified   # the mission flew at '/'
    MARKERS, SCENARIO, GAIN, BEAMS = (q(t) for t in (topics.MARKERS, topics.SCENARIO, topics.BEAM_PATTERN_GAIN,
                                                     topics.BEAMFORMING))
    msgs = decode(mission / 'bag', [MARKERS, SCENARIO, GAIN, BEAMS])
    scn = msgs[SCENARIO][-1]
    users = np.array([[p.x, p.y] for p in scn.users])
    targets = np.array([[p.x, p.y] for p in scn.targets])
    gains = {(g.header.stamp.sec, g.header.stamp.nanosec): g for g in msgs[GAIN]}
    beams = {}
    for b in msgs[BEAMS]:
        n, m = b.num_antennas, b.num_users
        beams[b.slot] = ((np.array(b.w_real) + 1j * np.array(b.w_imag)).reshape(m, n),
                         (np.array(b.gd_real) + 1j * np.array(b.gd_imag)).reshape(n, n))
    scenes = [a for a in msgs[MARKERS] if any(mk.ns == 'beam_grid' for mk in a.markers)]
    slot_s = scn.horizon_s / scn.num_slots
    # one scene per slot at least (the scene's stamp is the sim time of the sample it shows)
    slots = {slot_of(plan_time(a.markers[0].header.stamp), slot_s, scn.num_slots) for a in scenes}
    assert slots == set(range(scn.num_slots)), f'scenes for slots {sorted(slots)} of {scn.num_slots}'
    # A loaded machine can leave the recorder behind on the 100 Hz streams at shutdown (their
    # tail is then missing from the bag, latched /isac/markers is not): check the scenes whose
    # gain sample was recorded, and that these are most of them.
    matched = [a for a in scenes if (a.markers[0].header.stamp.sec, a.markers[0].header.stamp.nanosec) in gains]
    assert len(matched) >= max(1, len(scenes) // 2), (
        f'{len(matched)} of {len(scenes)} scenes have their gain sample in the bag ({len(gains)} samples)')
    below_seen = 0
    for arr in matched:
        ns = by_ns(arr)
        stamp = arr.markers[0].header.stamp
        assert all(mk.header.frame_id == 'map' for mk in arr.markers)
        g = gains[(stamp.sec, stamp.nanosec)]
        assert g.slot == slot_of(plan_time(stamp), slot_s, scn.num_slots)
        assert np.array_equal([[p.x, p.y] for p in ns['users'][0].points], users)
        assert np.array_equal([[p.x, p.y] for p in ns['targets'][0].points], targets)
        below = [j for j, (a, t) in enumerate(zip(g.gains_w, g.thresholds_w)) if a < t]
        assert [j for j, c in enumerate(ns['targets'][0].colors) if c.r > 0.5 and c.g < 0.5] == below
        below_seen += bool(below)
        w, gd = beams[g.slot]
        u = (g.uav_position.x, g.uav_position.y, g.uav_position.z)
        # the beams of the slot reproduce the recorded target gains (eq. 12, here) ...
        assert gain_eq12(u, w, gd, targets, scn.path_loss_exponent) == pytest.approx(np.array(g.gains_w), rel=1e-9)
        # ... and the grid colours are those gains over the ground
        cells = ns['beam_grid'][0]
        pts = np.array([[p.x, p.y] for p in cells.points])
        dbm = 10 * np.log10(gain_eq12(u, w, gd, pts, scn.path_loss_exponent) * 1e3)
        assert np.allclose(np.array([rgba(c) for c in cells.colors])[:, :3],
                           viridis(dbm, *bm.GAIN_RANGE_DBM)[:, :3], atol=MAP_TOL)
    print(f'{len(scenes)} scenes over {scn.num_slots} slots, {len(matched)} checked against their gain '
          f'sample, {below_seen} with a target below threshold')


def layout_topics(node, found):
    """Topic names a Foxglove layout refers to (3D panel topics, message paths)."""
    if isinstance(node, dict):
        for k, v in node.items():
            if k == 'topics' and isinstance(v, dict):
                found.update(v)
            elif k in ('value', 'topicPath', 'path') and isinstance(v, str) and v.startswith('/'):
                found.add(v.split('.', 1)[0])
            else:
                layout_topics(v, found)
    elif isinstance(node, list):
        for v in node:
            layout_topics(v, found)
    return found
