"""The world model (isac_common.world), its seeds (isac_common.seeds), the report model
(isac_common.reports) and the scenario's user_tracks: properties against hand computations."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from isac_common import seeds
from isac_common.limits import Limits
from isac_common.reports import Reporter, ReportModel
from isac_common.scenario import ScenarioError, load_scenario, scenario_from_dict
from isac_common.world import (VelocityTrack, WaypointTrack, World, WorldError, build_world, load_world_profiles,
                               profile_from_dict, world_profile)

PAPER = load_scenario('paper')
LO, HI = PAPER.users.min(axis=0), PAPER.users.max(axis=0)   # the users' box, computed here


def interp(wp: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation written out (held outside): the test's own reference."""
    out = np.empty((len(t), 2))
    for n, tt in enumerate(t):
        if tt <= wp[0, 0]:
            out[n] = wp[0, 1:]
        elif tt >= wp[-1, 0]:
            out[n] = wp[-1, 1:]
        else:
            k = max(i for i in range(len(wp) - 1) if wp[i, 0] <= tt)
            a = (tt - wp[k, 0]) / (wp[k + 1, 0] - wp[k, 0])
            out[n] = (1 - a) * wp[k, 1:] + a * wp[k + 1, 1:]
    return out


# -- tracks ----------------------------------------------------------------------------------
def test_waypoint_track_against_hand_interpolation() -> None:
    tr = WaypointTrack([[0, 0, 0], [2, 4, 0], [4, 4, 6]])
    assert np.allclose(tr.position(1.0), [2, 0]) and np.allclose(tr.position(3.0), [4, 3])
    assert np.allclose(tr.position(-1.0), [0, 0]) and np.allclose(tr.position(9.0), [4, 6])   # held outside
    assert np.allclose(tr.velocity(1.0), [2, 0]) and np.allclose(tr.velocity(3.0), [0, 3])
    assert np.allclose(tr.velocity(-1.0), 0) and np.allclose(tr.velocity(9.0), 0)
    t = np.array([-1.0, 0.0, 0.5, 2.0, 3.9, 4.0, 7.0])
    assert tr.position(t).shape == (7, 2) and np.allclose(tr.position(t), interp(tr.waypoints, t))


def test_velocity_track_and_world_shapes() -> None:
    tr = VelocityTrack([1.0, 2.0], [3.0, -1.0])
    assert np.allclose(tr.position(2.0), [7.0, 0.0]) and np.allclose(tr.velocity(-5.0), [3.0, -1.0])
    w = World([tr, WaypointTrack([[0, 0, 0], [2, 4, 0]])])
    t = np.linspace(-1, 3, 9)
    assert w.positions(1.0).shape == (2, 2) and w.positions(t).shape == (9, 2, 2)
    assert w.velocities(t).shape == (9, 2, 2) and w.present(t).shape == (9, 2) and w.present(0.0).shape == (2,)
    assert np.allclose(w.positions(t)[:, 1], interp(w.tracks[1].waypoints, t))
    assert np.allclose(w.positions(t)[:, 0], np.array([1.0, 2.0]) + t[:, None] * [3.0, -1.0])


@pytest.mark.parametrize('rows,word', [([[0, 0, 0], [0, 1, 1]], 'strictly increasing'),
                                       ([[1, 0, 0], [0.5, 1, 1]], 'strictly increasing'),
                                       ([[0, 0, math.nan]], 'finite'), ([[0, 0]], 'rows')])
def test_bad_waypoints(rows, word) -> None:
    with pytest.raises(ValueError, match=word):
        WaypointTrack(rows)


# -- profiles ----------------------------------------------------------------------------------
def test_shipped_profiles_state_the_issue_numbers() -> None:
    p = load_world_profiles()
    assert set(p) == {'static', 'walk', 'drive', 'churn'}
    assert p['walk'].values['speed_mps'] == 1.5
    assert (p['drive'].values['speed_min_mps'], p['drive'].values['speed_max_mps'], p['drive'].values['margin_m']) \
        == (8.0, 15.0, 100.0)
    with pytest.raises(WorldError, match="unknown world profile 'fly'"):
        world_profile('fly')
    with pytest.raises(WorldError, match="missing 'margin_m'"):
        profile_from_dict('w', {'kind': 'walk', 'speed_mps': 1.0, 'heading_interval_s': 2.0})
    with pytest.raises(WorldError, match='> 0'):
        profile_from_dict('w', {'kind': 'churn', 'mean_present_s': 1.0, 'mean_absent_s': -1.0, 'min_absent_s': 1.0})


def test_static_is_the_scenario() -> None:
    w = build_world(PAPER)
    t = np.linspace(-2, 40, 50)
    assert np.array_equal(w.positions(t), np.broadcast_to(PAPER.users, (50, 8, 2)))
    assert np.all(w.present(t)) and np.all(w.velocities(t) == 0)


@pytest.mark.parametrize('seed', [0, 1, 7])
def test_walk_speed_headings_and_box(seed) -> None:
    prof = world_profile('walk')
    margin, interval = prof.values['margin_m'], prof.values['heading_interval_s']
    lo, hi = LO - margin, HI + margin
    w = build_world(PAPER, 'walk', seed)
    for m, tr in enumerate(w.tracks):
        wp = tr.waypoints
        assert np.allclose(wp[0, 1:], PAPER.users[m]) and wp[0, 0] == 0 and math.isclose(wp[-1, 0], PAPER.horizon_s)
        seg = np.diff(wp[:, 1:], axis=0)
        dt = np.diff(wp[:, 0])
        speed = np.linalg.norm(seg, axis=1) / dt
        assert np.allclose(speed, 1.5, rtol=0, atol=1e-9), speed
        assert np.all(wp[:, 1:] >= lo - 1e-9) and np.all(wp[:, 1:] <= hi + 1e-9)
        for k in range(1, len(wp) - 1):   # a change of velocity: at a heading change or at a wall
            on_grid = abs(wp[k, 0] / interval - round(wp[k, 0] / interval)) < 1e-9
            vin, vout = seg[k - 1] / dt[k - 1], seg[k] / dt[k]
            wall = [a for a in range(2) if min(abs(wp[k, 1 + a] - lo[a]), abs(wp[k, 1 + a] - hi[a])) < 1e-9]
            if not on_grid:   # a reflection: on the wall, the normal component flipped, the other kept
                assert wall, (m, wp[k])
                for a in range(2):
                    assert math.isclose(vout[a], -vin[a] if a in wall else vin[a], abs_tol=1e-9)
    # sampled between the waypoints: the finite-difference speed and the box
    t = np.sort(np.random.default_rng(seed).uniform(0.01, PAPER.horizon_s - 0.01, 400))
    p = w.positions(t)
    assert np.all(p >= lo - 1e-9) and np.all(p <= hi + 1e-9)
    v = np.linalg.norm(w.velocities(t), axis=-1)
    assert np.allclose(v, 1.5, atol=1e-9)
    h = 1e-4
    fd = np.linalg.norm(w.positions(t + h) - w.positions(t - h), axis=-1) / (2 * h)
    assert np.median(fd) == pytest.approx(1.5, abs=1e-6)
    assert np.all(fd <= 1.5 + 1e-6)
    assert np.all(np.linalg.norm(w.positions(PAPER.horizon_s) - PAPER.users, axis=1) > 0)   # they walked


def test_walk_reflects_at_the_grown_box() -> None:
    """A long walk hits the box: waypoints on its edges, never beyond."""
    prof = world_profile('walk')
    lo, hi = LO - prof.values['margin_m'], HI + prof.values['margin_m']
    w = build_world(PAPER, 'walk', 2, horizon_s=3000.0)
    wp = np.concatenate([tr.waypoints[:, 1:] for tr in w.tracks])
    assert np.all(wp >= lo - 1e-9) and np.all(wp <= hi + 1e-9)
    assert np.isclose(wp.min(axis=0), lo).all() and np.isclose(wp.max(axis=0), hi).all()


@pytest.mark.parametrize('seed', [0, 3])
def test_drive_roads_speeds_and_u_turns(seed) -> None:
    lo, hi = LO - 100.0, HI + 100.0
    w = build_world(PAPER, 'drive', seed, horizon_s=300.0)
    speeds = []
    for m, tr in enumerate(w.tracks):
        wp = tr.waypoints
        seg = np.diff(wp[:, 1:], axis=0)
        speed = np.linalg.norm(seg, axis=1) / np.diff(wp[:, 0])
        assert np.all(speed >= 8 - 1e-9) and np.all(speed <= 15 + 1e-9) and np.ptp(speed) < 1e-9
        speeds.append(speed[0])
        assert np.all(wp[:, 1:] >= lo - 1e-9) and np.all(wp[:, 1:] <= hi + 1e-9)
        d = seg[0] / np.linalg.norm(seg[0])   # one straight road through the user's position
        rel = wp[:, 1:] - PAPER.users[m]
        assert np.allclose(rel[:, 0] * d[1] - rel[:, 1] * d[0], 0, atol=1e-6)
        assert len(wp) > 3
        for k in range(1, len(wp) - 1):    # U-turn at the box edge: reversed direction
            assert np.any(np.isclose(wp[k, 1:], lo) | np.isclose(wp[k, 1:], hi)), wp[k]
            assert np.allclose(seg[k] / np.linalg.norm(seg[k]), -seg[k - 1] / np.linalg.norm(seg[k - 1]))
    assert len(set(np.round(speeds, 6))) == len(speeds)    # seeded per user


def test_churn_presence() -> None:
    prof = world_profile('churn')
    w = build_world(PAPER, 'churn', 0, horizon_s=300.0)
    t = np.arange(0, 300, 0.05)
    here = w.present(t)
    assert np.all(here[0]) and np.array_equal(w.positions(t[:5]), np.broadcast_to(PAPER.users, (5, 8, 2)))
    changes = np.abs(np.diff(here.astype(int), axis=0)).sum(axis=0)
    assert np.all(changes >= 2)       # every user left and rejoined at least once in 300 s
    for p in w.presence:
        dur = p.absent[:, 1] - p.absent[:, 0]
        assert np.all(dur >= prof.values['min_absent_s'])
    # the fraction present about mean_present / (mean_present + mean_absent) (75 %), loosely
    assert 0.55 < here.mean() < 0.92
    again = build_world(PAPER, 'churn', 0, horizon_s=300.0)
    other = build_world(PAPER, 'churn', 1, horizon_s=300.0)
    assert all(np.array_equal(a.absent, b.absent) for a, b in zip(w.presence, again.presence))
    assert not all(np.array_equal(a.absent, b.absent) for a, b in zip(w.presence, other.presence))


@pytest.mark.parametrize('profile', ['walk', 'drive', 'churn'])
def test_same_seed_same_world_other_seed_other(profile) -> None:
    t = np.linspace(0, PAPER.horizon_s, 301)
    a, b, c = (build_world(PAPER, profile, s) for s in (5, 5, 6))
    assert np.array_equal(a.positions(t), b.positions(t)) and np.array_equal(a.present(t), b.present(t))
    assert not (np.array_equal(a.positions(t), c.positions(t)) and np.array_equal(a.present(t), c.present(t)))


def test_streams_are_named_and_independent() -> None:
    s = 42
    draws = {name: seeds.stream(s, name).standard_normal(8) for name in seeds.STREAM_IDS}
    legacy = np.random.default_rng(s).standard_normal(8)    # the plant's stream
    assert all(not np.allclose(d, legacy) for d in draws.values())
    assert not np.allclose(draws['world.tracks'], draws['world.reports'])
    assert np.array_equal(seeds.stream(s, 'world.tracks').standard_normal(8), draws['world.tracks'])
    assert not np.allclose(seeds.stream(s, 'world.reports', 3).uniform(size=4),
                           seeds.stream(s, 'world.reports', 4).uniform(size=4))
    for bad in (-1, 2 ** 63, True):
        with pytest.raises(ValueError):
            seeds.stream(bad, 'world.tracks')
    with pytest.raises(ValueError, match='unknown random stream'):
        seeds.stream(1, 'plant')


# -- reports -----------------------------------------------------------------------------------
def test_report_model_defaults_and_validation() -> None:
    m = ReportModel()
    assert (m.period_s, m.latency_s, m.noise_m, m.dropout) == (0.5, 0.3, 2.0, 0.0)
    for bad in ({'period_s': 0.0}, {'latency_s': -0.1}, {'noise_m': math.nan}, {'dropout': 1.5}):
        with pytest.raises(ValueError):
            ReportModel(**bad)


def test_reports_lag_by_the_latency_with_the_stated_noise() -> None:
    """Users on straight lines at 20 m/s: a latency off by 0.05 s would shift the mean by 1 m."""
    rng = np.random.default_rng(0)
    origins, vels = rng.uniform(0, 500, (8, 2)), rng.uniform(-20, 20, (8, 2))
    w = World([VelocityTrack(o, v) for o, v in zip(origins, vels)])
    rep = Reporter(w, ReportModel(), seed=9)
    errs, n_ticks = [], 1000
    for k in range(n_ticks):
        reports = rep.tick(k)
        assert [r.user_id for r in reports] == list(range(8))       # no dropout by default
        for r in reports:
            assert r.t_receipt == pytest.approx(0.5 * k) and r.t_report == pytest.approx(0.5 * k - 0.3)
            assert r.present and np.array_equal(r.covariance, 4.0 * np.eye(2))
            truth = origins[r.user_id] + (0.5 * k - 0.3) * vels[r.user_id]    # the test's own truth
            errs.append(r.position - truth)
    e = np.array(errs)
    n = len(e)
    assert np.all(np.abs(e.mean(axis=0)) < 4 * 2.0 / math.sqrt(n))             # mean 0 (4 sigma)
    assert np.all(np.abs(e.std(axis=0) - 2.0) < 4 * 2.0 / math.sqrt(2 * n))    # std 2 m (4 sigma)
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < 4 / math.sqrt(n)       # independent axes


def test_reports_are_deterministic_per_tick_and_seed() -> None:
    w = build_world(PAPER, 'walk', 1)
    a = Reporter(w, ReportModel(), seed=3)
    late = a.tick(7)
    ordered = [a.tick(k) for k in range(8)][7]
    assert all(np.array_equal(x.position, y.position) for x, y in zip(late, ordered))
    other = Reporter(w, ReportModel(), seed=4).tick(7)
    assert not any(np.array_equal(x.position, y.position) for x, y in zip(late, other))


def test_dropout_and_absent_users() -> None:
    w = build_world(PAPER, 'churn', 0, horizon_s=600.0)
    rep = Reporter(w, ReportModel(dropout=0.25), seed=2)
    got, absent, ticks = 0, 0, 1200
    for k in range(ticks):
        for r in rep.tick(k):
            got += 1
            p = w.presence[r.user_id]
            here = not np.any((p.absent[:, 0] <= r.t_report) & (r.t_report < p.absent[:, 1]))
            assert r.present == here
            if not here:
                absent += 1
                assert np.all(r.position == 0) and np.all(r.covariance == 0)
    n = 8 * ticks
    assert abs(got / n - 0.75) < 4 * math.sqrt(0.25 * 0.75 / n)
    assert absent > 0


# -- the scenario's own tracks ----------------------------------------------------------------
def _quick() -> dict:
    return load_scenario('quick').to_dict()


def test_shipped_scenarios_have_no_tracks_and_tracks_round_trip() -> None:
    for name in ('paper', 'quick'):
        assert 'user_tracks' not in load_scenario(name).to_dict()
    d = _quick()
    d['user_tracks'] = [{'velocity': [1.0, -2.0]}] + [{'waypoints': [[0, 1, 2], [5, 3, 4]]}] * 7
    s = scenario_from_dict(d)
    again = scenario_from_dict(yaml.safe_load(yaml.safe_dump(s.to_dict())))
    assert again.to_dict()['user_tracks'] == d['user_tracks']     # 1 == 1.0: the numbers survive
    assert again.to_dict() == s.to_dict()
    w = build_world(again)
    assert np.allclose(w.positions(2.0)[0], s.users[0] + 2.0 * np.array([1.0, -2.0]))
    assert np.allclose(w.positions(2.5)[1], [2.0, 3.0])
    with pytest.raises(WorldError, match='user_tracks'):
        build_world(again, 'walk', 0)


@pytest.mark.parametrize('tracks,field,word', [
    ([{'waypoints': [[0, 1, 2], [3, 1, 2], [2, 0, 0]]}] * 8, 'user_tracks[0]', 'strictly increasing'),
    ([{'waypoints': [[0, 1, 2], [0, 1, 3]]}] * 8, 'user_tracks[0]', 'strictly increasing'),
    ([{'waypoints': [[0, 1, 2]]}] * 3, 'user_tracks', '3 tracks for 8 users'),
    ([{'velocity': [1, 2, 3]}] * 8, 'user_tracks[0]', 'velocity'),
    ([{'speed': 3}] * 8, 'user_tracks[0]', 'waypoints'),
    ([{'waypoints': [[i, 0, 0] for i in range(11)]}] * 8, 'user_tracks[0].waypoints', 'max_track_waypoints'),
])
def test_bad_tracks_one_line(tracks, field, word) -> None:
    d = _quick()
    d['user_tracks'] = tracks
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(d, source='s.yaml', limits=Limits(max_track_waypoints=10))
    line = str(exc.value)
    assert '\n' not in line and f"scenario field '{field}'" in line and word in line and line.startswith('s.yaml: ')


def test_nan_track_in_a_file_is_one_line(tmp_path) -> None:
    d = _quick()
    text = yaml.safe_dump(d) + 'user_tracks:\n' + ''.join('- {waypoints: [[0, 1, .nan]]}\n' for _ in range(8))
    p = tmp_path / 'nan.yaml'
    p.write_text(text)
    with pytest.raises(ScenarioError) as exc:
        load_scenario(p)
    assert str(p) in str(exc.value) and '\n' not in str(exc.value)


def test_the_documented_profile_table_states_the_shipped_numbers() -> None:
    """docs/STUDIES.md "World profiles" repeats worlds.yaml's numbers for the reader: they agree."""
    from pathlib import Path
    doc = (Path(__file__).resolve().parents[4] / 'docs' / 'STUDIES.md').read_text()
    rows = {line.split('|')[1].strip().strip('`'): line for line in doc.splitlines()
            if line.startswith('| `') and line.split('|')[1].strip().strip('`') in ('walk', 'drive', 'churn')}
    p = {n: pr.values for n, pr in load_world_profiles().items()}
    assert f"speed {p['walk']['speed_mps']:g} m/s, interval {p['walk']['heading_interval_s']:g} s, " \
           f"margin {p['walk']['margin_m']:g} m" in rows['walk']
    assert f"{p['drive']['speed_min_mps']:g}-{p['drive']['speed_max_mps']:g} m/s, margin {p['drive']['margin_m']:g} m" \
        in rows['drive']
    assert f"mean present {p['churn']['mean_present_s']:g} s, mean absent {p['churn']['mean_absent_s']:g} s, " \
           f"min absent {p['churn']['min_absent_s']:g} s" in rows['churn']
    m = ReportModel()
    assert f'every {m.period_s:g} s' in doc and f'the truth {m.latency_s:g} s before receipt' in doc \
        and f'{m.noise_m:g} m per axis' in doc


def test_oracle_tracks_fly_as_the_same_world():
    """--oracle: the world's tracks as a scenario's user_tracks (through its dict, as OUT/scenario.yaml) give,
    with the static profile, the positions of the world they came from; static and churn have none."""
    from isac_common.scenario import load_scenario
    from isac_common.world import oracle_tracks
    quick = load_scenario('quick')
    for profile in ('walk', 'drive'):
        truth = build_world(quick, profile, 5)
        scn = quick.replace(user_tracks=[t.to_dict() for t in oracle_tracks(quick, profile, 5)])
        t = np.linspace(-1.0, quick.horizon_s + 2.0, 257)
        flown = build_world(scn, 'static', 5)
        np.testing.assert_allclose(flown.positions(t), truth.positions(t), rtol=0, atol=1e-9)
        np.testing.assert_allclose(flown.velocities(t[1:-1]), truth.velocities(t[1:-1]), rtol=0, atol=1e-9)
        assert np.max(np.abs(flown.positions(quick.horizon_s) - quick.users)) > 1.0   # they move
    for profile in ('static', 'churn'):
        with pytest.raises(WorldError):
            oracle_tracks(quick, profile, 5)
