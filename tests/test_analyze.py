"""`isac analyze` on synthetic mission bags written with rosbags from known trajectories and
series: every metric against its closed-form value, the time alignment, the figures, the
bad-input exit codes, partial bags and an unclosed bag."""
from __future__ import annotations

import hashlib
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest

from graph import ISAC, ROOT

import synthetic_bag as syn  # noqa: E402

from isac_analysis import analyze  # noqa: E402

FIGURES = ['trajectory', 'sensing_margin', 'beam_gain', 'user_rates', 'tracking_error']
# tests about metrics, not figure files: PNG only (PDF and SVG cost ~5 s CPU an analysis;
# test_metrics_match_closed_form keeps the default and checks all three formats)
PNG_ONLY = ('--figure-formats', 'png')


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([ISAC, 'analyze', *args], capture_output=True, text=True, timeout=600, cwd=ROOT)


# flight bounds of the run (params.yaml): the shipped ones, or loose enough for the synthetic flight
LOOSE = {'flight_tolerance_m': 2.5, 'max_below_threshold_fraction': 0.6, 'max_saturation_fraction': 0.05}


@pytest.mark.parametrize('t0,bounds', [(1.0, None), (3.0, LOOSE)], ids=['plan-start-1s', 'plan-start-3s-loose'])
def test_metrics_match_closed_form(tmp_path, t0, bounds):
    bag = syn.write_bag(tmp_path / 'bag', t0=t0)
    params = syn.write_params(tmp_path, seed=7, beam_mode='online', bounds=bounds)
    out = tmp_path / 'out'
    assert analyze.main([str(bag), '--out', str(out), '--quiet']) == 0
    m = json.loads((out / 'metrics.json').read_text())
    prov = m['provenance']
    assert prov['seed'] == 7 and prov['beam_mode'] == 'online'
    assert prov['params_sha256'] == hashlib.sha256(params.read_bytes()).hexdigest()
    assert prov['planner']['outer_iterations'] == 1 and prov['planner']['phase'] == 'done'
    assert len(prov['scenario_sha256']) == 64 and prov['analysed_commit']
    for key, want in syn.EXPECTED.items():
        assert m[key] == pytest.approx(want, abs=1e-3), key
    assert m['time_alignment']['plan_start_sim_time_s'] == pytest.approx(t0)
    assert m['scheme'] == 'P2' and m['scenario'] == 'synthetic'
    assert m['theta_th_w'] == pytest.approx(syn.TH)
    assert m['theta_th_dbm'] == pytest.approx(10 * math.log10(syn.TH * 1e3))
    assert m['horizon_s'] == syn.T
    assert m['final_position_error_odometry_m'] == pytest.approx(syn.D0, abs=1e-6)
    assert m['max_speed_mps'] == pytest.approx(syn.max_speed(), rel=1e-4)
    assert m['actual_user_avg_rates'] == pytest.approx([2.5, 2.5], abs=1e-9)
    t = {x['index']: x for x in m['targets']}
    assert t[0]['time_below_threshold_s'] == pytest.approx(syn.T / 2, abs=1e-6)
    assert t[0]['min_margin_db'] == pytest.approx(10 * math.log10(0.5), abs=1e-9)
    assert t[1]['time_below_threshold_s'] == 0.0 and t[2]['time_below_threshold_s'] == 0.0
    assert t[1]['min_margin_db'] == pytest.approx(10 * math.log10(2.0))
    assert t[0]['position'] == [500.0, 600.0, 0.0]
    assert m['fig8_target'] == 0
    # the only warning: target 0's violation on (T/2, T), said with its worst margin
    assert len(m['warnings']) == 1 and 'worst target 0' in m['warnings'][0], m['warnings']
    assert m['message_counts']['/uav/odometry'] == 2001
    # the verdict, against the run's bounds: the flight ends D0 = 2 m off, T/2 = 10 s of its T = 20 s
    # below threshold, rotors never saturated
    tol, below, sat = (2.5, 0.6 * syn.T, 0.05 * syn.T) if bounds else (1.0, 0.01 * syn.T, 0.05 * syn.T)
    v = m['verdict']
    assert {n: (b['measured'], b['allowed'], b['held']) for n, b in v['bounds'].items()} == {
        'final_position_error': (syn.D0, tol, syn.D0 <= tol),
        'time_below_threshold': (pytest.approx(syn.T / 2), pytest.approx(below), syn.T / 2 <= below),
        'rotor_saturation': (0.0, pytest.approx(sat), True)}
    assert v['held'] is bool(bounds) and v['status'] == ('done' if bounds else 'completed with violations')
    for name in FIGURES:
        png = out / 'figures' / f'{name}.png'
        assert png.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and png.stat().st_size > 5000, name
        assert (out / 'figures' / f'{name}.pdf').read_bytes()[:5] == b'%PDF-', name
        assert b'<svg' in (out / 'figures' / f'{name}.svg').read_bytes()[:2000], name


def test_misaligned_plan_would_show_as_tracking_error(tmp_path):
    """Without FlightStatus the default alignment (plan start at sim time 1 s) is used and
    said; a bag whose plan started at 3 s then shows the 2 s lag as a large error."""
    topics = {'/isac/scenario', '/isac/plan/waypoints', '/uav/odometry'}
    ok = syn.write_bag(tmp_path / 'ok', t0=1.0, topics=topics)
    lag = syn.write_bag(tmp_path / 'lag', t0=3.0, topics=topics)
    assert analyze.main([str(ok), '--out', str(tmp_path / 'o1'), '--quiet', *PNG_ONLY]) == 0
    assert analyze.main([str(lag), '--out', str(tmp_path / 'o2'), '--quiet', *PNG_ONLY]) == 0
    m1 = json.loads((tmp_path / 'o1' / 'metrics.json').read_text())
    m2 = json.loads((tmp_path / 'o2' / 'metrics.json').read_text())
    assert m1['tracking_rms_error_m'] == pytest.approx(syn.EXPECTED['tracking_rms_error_m'], abs=1e-3)
    assert m2['tracking_rms_error_m'] > 20  # 2 s behind on a 100 m circle at 31 m/s
    assert any('assumed plan start' in w for w in m1['warnings'])


def test_partial_bag_gives_nulls_and_warnings(tmp_path):
    bag = syn.write_bag(tmp_path / 'bag', topics={'/isac/scenario', '/uav/odometry'})
    out = tmp_path / 'out'
    assert analyze.main([str(bag), '--out', str(out), '--quiet', *PNG_ONLY]) == 0
    m = json.loads((out / 'metrics.json').read_text())
    for key in ('planned_avg_rate', 'actual_avg_rate', 'min_gain_margin_db', 'tracking_rms_error_m',
                'final_position_error_m', 'planning_wall_time_s', 'scheme'):
        assert m[key] is None, key
    assert m['final_position_error_odometry_m'] == pytest.approx(syn.D0, abs=1e-6)
    assert m['max_speed_mps'] == pytest.approx(syn.max_speed(), rel=1e-4)
    text = ' '.join(m['warnings'])
    for topic in ('/isac/plan/beamforming', '/isac/comm/rates', 'beam_pattern_gain', 'complete', 'planner'):
        assert topic in text, topic
    assert (out / 'figures' / 'trajectory.png').is_file()
    assert not (out / 'figures' / 'beam_gain.png').exists()
    assert not (out / 'figures' / 'sensing_margin.png').exists()


def test_sqlite_bag_and_unclosed_bag(tmp_path):
    from rosbags.rosbag2 import StoragePlugin
    bag = syn.write_bag(tmp_path / 'bag', storage=StoragePlugin.SQLITE3)
    assert analyze.main([str(bag), '--out', str(tmp_path / 'o1'), '--quiet', *PNG_ONLY]) == 0
    m = json.loads((tmp_path / 'o1' / 'metrics.json').read_text())
    assert m['tracking_rms_error_m'] == pytest.approx(syn.EXPECTED['tracking_rms_error_m'], abs=1e-3)
    # An MCAP bag whose writer never wrote metadata.yaml (recorder killed): repaired copy.
    mcap = syn.write_bag(tmp_path / 'killed')
    (mcap / 'metadata.yaml').unlink()
    assert analyze.main([str(mcap), '--out', str(tmp_path / 'o2'), '--quiet', *PNG_ONLY]) == 0
    m2 = json.loads((tmp_path / 'o2' / 'metrics.json').read_text())
    assert m2['actual_avg_rate'] == pytest.approx(syn.EXPECTED['actual_avg_rate'], abs=1e-9)
    assert any('was not closed' in w for w in m2['warnings'])
    assert not (mcap / 'metadata.yaml').exists()  # original untouched


def test_default_out_is_the_bag_parent_via_the_cli(tmp_path):
    bag = syn.write_bag(tmp_path / 'bag')
    r = run_cli(str(bag))
    assert r.returncode == 0, r.stderr
    assert 'R_ave [bits/s/Hz]: planned 3.050  actual 2.500' in r.stdout
    assert (tmp_path / 'metrics.json').is_file() and (tmp_path / 'figures' / 'trajectory.png').is_file()


def _one_clear_line(r: subprocess.CompletedProcess, text: str) -> None:
    assert r.returncode == 2, r.stdout + r.stderr
    assert 'Traceback' not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith('isac analyze: error:') and text in lines[0], r.stderr


def test_bad_input_exits_non_zero_with_one_line(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore
    out = tmp_path / 'out'
    _one_clear_line(run_cli(str(tmp_path / 'missing'), '--out', str(out)), 'does not exist')
    (tmp_path / 'notes.txt').write_text('not a bag')
    _one_clear_line(run_cli(str(tmp_path / 'notes.txt'), '--out', str(out)), 'not a rosbag2 bag')
    empty = tmp_path / 'emptydir'
    empty.mkdir()
    _one_clear_line(run_cli(str(empty), '--out', str(out)), 'no metadata.yaml')
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9}\n')
    _one_clear_line(run_cli(str(broken), '--out', str(out)), 'cannot read bag')
    ts = get_typestore(Stores.ROS2_KILTED)
    other = tmp_path / 'other'
    with Writer(other, version=9) as w:
        c = w.add_connection('/chatter', 'std_msgs/msg/String', typestore=ts)
        w.write(c, 1, ts.serialize_cdr(ts.types['std_msgs/msg/String'](data='hi'), 'std_msgs/msg/String'))
    _one_clear_line(run_cli(str(other), '--out', str(out)), 'none of the mission topics')
    assert not out.exists()  # nothing written for bad input


def test_samples_received_out_of_order_give_the_same_metrics(tmp_path):
    """A loaded machine can record the 100 Hz streams slightly out of order: the metrics take the
    samples in sim-time order (the final error is the last sample in time, not in arrival)."""
    from isac_analysis import metrics as mx
    bag = syn.write_bag(tmp_path / 'bag', t0=1.0)
    syn.write_params(tmp_path)
    data = analyze.load_mission(bag)
    want = mx.compute(data)
    rng = np.random.default_rng(3)
    for name in ('odometry', 'rates', 'gains'):
        s = getattr(data, name)
        perm = rng.permutation(len(s))
        i = int(np.flatnonzero(perm == len(s) - 1)[0])
        perm[[0, i]] = perm[[i, 0]]                       # the last sample in time arrives first
        setattr(data, name, mx.Series(s.stamp_s[perm], s.recv_s[perm], {k: v[perm] for k, v in s.values.items()}))
    got = mx.compute(data)
    for key in ('final_position_error_odometry_m', 'tracking_rms_error_m', 'tracking_max_error_m',
                'actual_avg_rate', 'time_below_threshold_s', 'min_gain_margin_db', 'max_speed_mps'):
        assert got[key] == pytest.approx(want[key], rel=1e-12, abs=1e-12), key
    assert want['final_position_error_odometry_m'] == pytest.approx(syn.D0, abs=1e-6)


def test_actual_rates_are_taken_at_the_true_user_positions(tmp_path):
    """A bag with the ground truth isac/world/users (users moving at constant velocities, user 1
    leaving at 12 s): the actual rates are (11) of the beams in force at every odometry sample with
    the users where the truth puts them then (recomputed here with the test's own formulas and the
    synthetic world's closed-form tracks), not /isac/comm/rates (the monitor's, kept as
    monitor_avg_rate); user_rates_true.csv is the per-user series. The same bag without the truth
    analyses as before (the comm rates)."""
    import dataclasses
    import csv
    from paper_formulas import paper_rates
    bag = syn.write_bag(tmp_path / 'bag', beams=True, world=True)
    out = tmp_path / 'out'
    assert analyze.main([str(bag), '--out', str(out), '--quiet', *PNG_ONLY]) == 0
    m = json.loads((out / 'metrics.json').read_text())
    assert m['actual_rate_positions'] == 'true'
    assert m['monitor_avg_rate'] == pytest.approx(2.5, abs=1e-9)
    # reference: the same odometry samples the bag holds, the plan's beams of their slot
    from isac_analysis.metrics.series import _scenario_object
    data = analyze.load_mission(bag, '/')
    scn = _scenario_object(data.scenario)
    t = data.odometry.stamp_s - 1.0
    pos = data.odometry.values['position'][:, :2]
    starts = np.array([a for a, _b, _w in syn.SLOTS])
    wsr, ur = np.empty(len(t)), np.empty((len(t), 2))
    for k, (tk, p) in enumerate(zip(t, pos)):
        n = int(np.searchsorted(starts, tk + 1e-9, side='right') - 1)
        w, gd = syn.synthetic_beams(n)
        xy, present = syn.true_users(tk)
        r = paper_rates(p, w, gd, dataclasses.replace(scn, users=xy)) * present
        ur[k], wsr[k] = r, float(r @ scn.user_weights)
    trap = lambda y: float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / syn.T)  # noqa: E731
    assert m['actual_avg_rate'] == pytest.approx(trap(wsr), rel=1e-9)
    assert m['actual_user_avg_rates'] == pytest.approx([trap(ur[:, 0]), trap(ur[:, 1])], rel=1e-9)
    assert abs(m['actual_avg_rate'] - 2.5) > 0.1     # not the monitor's series
    # at the scenario's (take-off) positions the rates differ: the users' motion matters here
    static = np.array([float(paper_rates(p, *syn.synthetic_beams(int(np.searchsorted(starts, tk + 1e-9, 'right') - 1)),
                                         scn) @ scn.user_weights) for tk, p in zip(t[::50], pos[::50])])
    assert np.max(np.abs(static - wsr[::50])) > 1e-3
    with open(out / 'figures' / 'user_rates_true.csv') as f:
        rows = list(csv.reader(f))
    head, body = rows[0], np.array(rows[1:], float)
    col = {h.split(' ')[0].split('[')[0]: i for i, h in enumerate(head)}
    got = body[:, [i for h, i in col.items() if h.startswith('rate_bps_hz_user_')]]
    np.testing.assert_allclose(got, ur, rtol=1e-6, atol=1e-9)
    late = body[:, 0] >= syn.WORLD_LEAVE_S
    assert np.all(got[late, 1] == 0) and np.all(got[~late, 1] > 0)
    # the same bag without the ground truth: the comm rates, as before
    old = syn.write_bag(tmp_path / 'old', beams=True)
    assert analyze.main([str(old), '--out', str(tmp_path / 'out_old'), '--quiet', *PNG_ONLY]) == 0
    m_old = json.loads((tmp_path / 'out_old' / 'metrics.json').read_text())
    assert m_old['actual_rate_positions'] == 'scenario'
    assert m_old['actual_avg_rate'] == pytest.approx(2.5, abs=1e-9)
