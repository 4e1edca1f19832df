"""What `isac analyze` writes for a researcher, on a synthetic bag with known series:
the sensing figure's data shows the worst (non-default) target and its interval, the
planned rate curve is the reported metric, every metrics field has a declared unit and
is documented, every figure comes as PNG/PDF/SVG with its CSV, and an existing
metrics.json is not overwritten without --force."""
from __future__ import annotations

import csv
import json
import math
import re
import sys
from pathlib import Path

import numpy as np
import pytest

from graph import ROOT

sys.path.insert(0, str(Path(__file__).parent / 'helpers'))
import synthetic_bag as syn  # noqa: E402

from isac_analysis import analyze  # noqa: E402

# target 2 (not the Fig. 8 target 0) dips to 0.2 th at t = 5 s: below threshold on (4, 6) s
DIP = (2, 5.0, 2.25, 1.8)
UNIT_WORDS = {'1', 'count', 'index', 'text', 'bool', 'path', 'sha256'}
PHYSICAL = re.compile(r'^(s|m|m/s|W|dB|dBm|bits/s/Hz)$')


@pytest.fixture(scope='module')
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp('dip')
    bag = syn.write_bag(d / 'bag', dip=DIP)
    syn.write_params(d)
    assert analyze.main([str(bag), '--quiet']) == 0
    return d, json.loads((d / 'metrics.json').read_text())


def rows(path: Path) -> list[dict]:
    with open(path, newline='') as fh:
        return list(csv.DictReader(fh))


def test_sensing_data_shows_the_worst_non_default_target_and_its_interval(run):
    d, m = run
    assert m['fig8_target'] == 0   # the Fig. 8 target is not the one that breaks the threshold first
    lo, hi = syn.dip_interval(DIP)
    r = rows(d / 'figures' / 'sensing_margin.csv')
    t = np.array([float(x['t_s']) for x in r])
    worst = np.array([float(x['worst_margin_db']) for x in r])
    wt = np.array([int(x['worst_target']) for x in r])
    viol = np.array([int(x['violated']) for x in r])
    inside = (t > lo + 1e-6) & (t < hi - 1e-6)
    assert inside.sum() >= 30 and (wt[inside] == 2).all() and (viol[inside] == 1).all()
    around = ((t > lo - 1.0) & (t < lo - 0.01)) | ((t > hi + 0.01) & (t < hi + 1.0))
    assert around.any() and (viol[around] == 0).all()
    # target 2's column against its closed-form gain 2 - depth * tri(t)
    j, c, h, depth = DIP
    want = 10 * np.log10(2 - depth * np.maximum(0.0, 1 - np.abs(t - c) / h))
    assert np.array([float(x['margin_db_target_2']) for x in r]) == pytest.approx(want, abs=1e-9)
    k = int(np.argmin(worst))
    assert t[k] == pytest.approx(c) and worst[k] == pytest.approx(10 * math.log10(2 - depth), abs=1e-9)
    ivs = rows(d / 'figures' / 'sensing_violations.csv')
    dip_rows = [iv for iv in ivs if iv['targets'] == '2']
    assert len(dip_rows) == 1
    assert float(dip_rows[0]['start_s']) == pytest.approx(lo, abs=0.05)
    assert float(dip_rows[0]['end_s']) == pytest.approx(hi, abs=0.05)
    assert float(dip_rows[0]['min_margin_db']) == pytest.approx(10 * math.log10(2 - depth), abs=1e-9)
    assert [iv['targets'] for iv in ivs] == ['2', '0']   # and target 0's (T/2, T)
    assert m['worst_target']['index'] == 2 and m['worst_target']['time_s'] == pytest.approx(c)
    # flight violations, not plan violations: the plan (slot gains 1.2 th and 2 th) holds throughout
    assert m['planned_min_margin_db'] == pytest.approx(10 * math.log10(1.2))
    assert m['violation_split']['in_plan_s'] == 0.0
    assert m['violation_split']['flight_only_s'] == pytest.approx(hi - lo + syn.T / 2, abs=0.05)
    assert m['time_below_threshold_s'] == pytest.approx(m['violation_split']['flight_only_s'])


def test_planned_rate_curve_is_the_reported_planned_rate(run):
    d, m = run
    r = rows(d / 'figures' / 'user_rates_planned.csv')
    t = np.array([float(x['t_s']) for x in r])
    y = np.array([float(x['planned_weighted_sum_rate_bps_hz']) for x in r])
    mean = float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)) / syn.T)
    closed_form = sum((b - a) * w for a, b, w in syn.SLOTS) / syn.T
    assert mean == pytest.approx(closed_form, abs=1e-12)
    assert m['planned_avg_rate'] == pytest.approx(closed_form, abs=1e-12)


def _leaves(obj, prefix=''):
    """Every leaf path of a JSON object, list elements folded to ``[]``."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _leaves(v, f'{prefix}.{k}' if prefix else k)
    elif isinstance(obj, list) and obj and isinstance(obj[0], dict):
        for v in obj:
            yield from _leaves(v, prefix + '[]')
    else:
        yield prefix


def test_every_metrics_field_has_a_unit_and_is_documented(run):
    _d, m = run
    units = m['units']
    outputs = (ROOT / 'docs' / 'METRICS.md').read_text()
    missing = []
    for path in sorted(set(_leaves({k: v for k, v in m.items() if k != 'units'}))):
        parts = path.split('.')
        # a mapping declared as ``a.*`` covers every key under it
        declared = path in units or any('.'.join(parts[:i]) + '.*' in units for i in range(1, len(parts)))
        if not declared:
            missing.append(path)
    assert not missing, f'metrics fields without a declared unit: {missing}'
    for path, unit in units.items():
        assert unit in UNIT_WORDS or PHYSICAL.match(unit), (path, unit)
        assert f'`{path}`' in outputs, f'docs/METRICS.md does not document {path}'


def test_every_figure_has_pdf_svg_and_its_data(run):
    d, m = run
    assert set(m['figures']) == {f'figures/{n}.png' for n in
                                 ('trajectory', 'sensing_margin', 'beam_gain', 'user_rates', 'tracking_error')}
    for png in m['figures']:
        p = d / png
        assert p.with_suffix('.pdf').read_bytes()[:5] == b'%PDF-'
        assert b'<svg' in p.with_suffix('.svg').read_bytes()[:2000]
        assert any(f.startswith(png[:-4]) for f in m['data_files']), png
    shared = {'figures/figure_notes.csv': 'key', 'figures/scene.csv': 'kind', 'figures/beam_map_beams.csv': 'slot'}
    for f in m['data_files']:
        header = (d / f).read_text().splitlines()[0].split(',')
        assert header[0] == shared.get(f, header[0]) and (f in shared or header[0] in ('t_s', 'start_s')), (f, header)
    # tracking error in mm (the synthetic flight is D0 + D1 sin(.) m off the plan)
    e = np.array([float(x['error_mm']) for x in rows(d / 'figures' / 'tracking_error.csv')])
    assert e.max() == pytest.approx((syn.D0 + syn.D1) * 1e3, rel=1e-3)


def test_existing_metrics_need_force_and_the_mcap_path_is_accepted(run, tmp_path, capsys):
    d, _m = run
    before = (d / 'metrics.json').read_bytes()
    assert analyze.main([str(d / 'bag'), '--quiet']) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('isac analyze: error:') and '--force' in err[0]
    assert (d / 'metrics.json').read_bytes() == before
    # the .mcap file itself, into a fresh directory, and over an existing one with --force
    mcap = next((d / 'bag').glob('*.mcap'))
    out = tmp_path / 'again'
    out.mkdir()
    (out / 'metrics.json').write_text('{}')
    assert analyze.main([str(mcap), '--out', str(out), '--force', '--quiet', '--figure-formats', 'png']) == 0
    again = json.loads((out / 'metrics.json').read_text())
    assert again['worst_target']['index'] == 2 and again['bag'] == str((d / 'bag').resolve())


def test_planned_rate_and_margins_along_the_plan_with_beams(tmp_path):
    """With beams in the bag the planned rate and margins are eq. (11) and (12) along the
    planned waypoints with the beams of the slot in force, here recomputed from the
    closed-form plan and the slot table of the synthetic bag, with the tests' own formulas
    (tests/helpers/paper_formulas.py, not isac_beamformer.channel)."""
    from isac_common.scenario import load_scenario
    from paper_formulas import beams_gains, paper_rates
    bag = syn.write_bag(tmp_path / 'bag', beams=True, topics={
        '/isac/scenario', '/isac/plan/waypoints', '/isac/plan/beamforming', '/isac/comm/rates', '/uav/flight_status'})
    out = tmp_path / 'out'
    assert analyze.main([str(bag), '--out', str(out), '--quiet']) == 0
    m = json.loads((out / 'metrics.json').read_text())
    assert m['planned_avg_rate_method'] == 'along_plan' and m['planned_margin_method'] == 'along_plan'
    scn = load_scenario('paper').replace(
        altitude=syn.ALTITUDE, num_antennas=syn.N_ANT, p_max_w=1.0, beta0=1e-4, noise_power_w=1e-12,
        path_loss_exponent=2.0, users=np.array([[400.0, 500.0], [600.0, 700.0]]), user_weights=np.array([0.5, 0.5]),
        targets=np.array([[500.0, 600.0], [540.0, 610.0], [460.0, 590.0]]), gain_thresholds_w=np.full(3, syn.TH))
    t = np.linspace(0, syn.T, 2001)
    pos = syn.planned(t)
    wsr = np.empty_like(t)
    gains = np.empty((len(t), 3))
    for n, (a, b, _w) in enumerate(syn.SLOTS):
        k = (t >= a) & ((t < b) | (n == len(syn.SLOTS) - 1))
        W, G = syn.synthetic_beams(n)
        wsr[k] = [scn.user_weights @ paper_rates(p, W, G, scn) for p in pos[k]]
        gains[k] = [beams_gains(p, W, G, scn) for p in pos[k]]
    want = float(np.sum(0.5 * (wsr[1:] + wsr[:-1]) * np.diff(t)) / syn.T)
    assert m['planned_avg_rate'] == pytest.approx(want, rel=1e-9)
    r = rows(out / 'figures' / 'user_rates_planned.csv')
    tc = np.array([float(x['t_s']) for x in r])
    yc = np.array([float(x['planned_weighted_sum_rate_bps_hz']) for x in r])
    assert float(np.sum(0.5 * (yc[1:] + yc[:-1]) * np.diff(tc)) / syn.T) == pytest.approx(want, rel=1e-9)
    margin = 10 * np.log10(gains / syn.TH)
    assert m['planned_min_margin_db'] == pytest.approx(margin.min(), abs=1e-9)
    assert m['planned_worst_target']['index'] == int(np.argmin(margin.min(axis=0)))
