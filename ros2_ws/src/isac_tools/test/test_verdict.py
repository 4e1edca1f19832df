"""The flight verdict (isac_analysis.verdict) against hand-built metrics, its bounds' validation
(also by `isac mission` before anything starts), and how sweeps and studies report the cells
that missed their bounds (no ROS graph)."""
import json
from pathlib import Path

import pytest
import yaml

from isac_analysis import verdict as vd
from isac_tools.cells import flown_status
from isac_tools.cluster import report_written
from isac_bringup.mission import main as mission_main
from isac_tools.study import summary

CONFIG = Path(__file__).resolve().parents[2] / 'isac_bringup' / 'config'
DEFAULTS = vd.FlightBounds(flight_tolerance_m=1.0, max_below_threshold_fraction=0.01, max_saturation_fraction=0.05)


def flight(final=0.3, below=0.0, saturated=0.0, horizon=10.0) -> dict:
    return {'final_position_error_m': final, 'time_below_threshold_s': below, 'saturation_time_s': saturated,
            'horizon_s': horizon}


def test_shipped_bounds_are_the_documented_defaults():
    assert vd.default_bounds() == DEFAULTS
    section = yaml.safe_load((CONFIG / 'mission.yaml').read_text())[vd.SECTION]['ros__parameters']
    assert section == {'flight_tolerance_m': 1.0, 'max_below_threshold_fraction': 0.01,
                       'max_saturation_fraction': 0.05}


def test_the_issues_47_m_flight_completes_with_violations_naming_each_missed_bound():
    # quick P2 under the storm wind (issue 27): 47.7 m off, rotors saturated 8.76 s of 10 s
    v = vd.judge(flight(final=47.7, below=0.0, saturated=8.76), DEFAULTS)
    assert v['held'] is False and v['status'] == 'completed with violations' and v['not_judged'] == []
    b = v['bounds']
    assert b['final_position_error'] == {'measured': 47.7, 'allowed': 1.0, 'unit': 'm', 'held': False}
    assert b['rotor_saturation'] == {'measured': 8.76, 'allowed': pytest.approx(0.5), 'unit': 's', 'held': False}
    assert b['time_below_threshold'] == {'measured': 0.0, 'allowed': pytest.approx(0.1), 'unit': 's', 'held': True}
    line = vd.describe(v)
    assert line == ('completed with violations: final position error 47.7 m vs allowed 1 m; '
                    'rotor saturation 8.76 s vs allowed 0.5 s')


@pytest.mark.parametrize('metrics,broken', [
    (flight(final=1.0, below=0.1, saturated=0.5), []),                          # every bound exactly met
    (flight(final=1.0001), ['final_position_error']),
    (flight(below=0.1001), ['time_below_threshold']),                           # 1 % of 10 s is 0.1 s
    (flight(saturated=0.5001), ['rotor_saturation']),                           # 5 % of 10 s is 0.5 s
    (flight(below=0.3, saturated=0.3, horizon=20.0), ['time_below_threshold']),  # 0.2 s and 1 s allowed
    (flight(final=None), ['final_position_error']),                             # not measured: not certified
    (flight(below=float('nan')), ['time_below_threshold']),
    (flight(horizon=None), ['time_below_threshold', 'rotor_saturation']),       # no horizon: nothing allowed
])
def test_a_bound_holds_only_when_measured_and_within_its_allowance(metrics, broken):
    v = vd.judge(metrics, DEFAULTS)
    assert [n for n, r in v['bounds'].items() if not r['held']] == broken
    assert v['held'] is (not broken)
    assert vd.describe(v).startswith('done' if not broken else 'completed with violations: ')
    for name in broken:
        assert name.replace('_', ' ') in vd.describe(v)


def test_plant_bounds_alone_leave_sensing_not_judged():
    v = vd.judge({'final_position_error_m': 0.2, 'saturation_time_s': 0.0, 'horizon_s': 10.0}, DEFAULTS,
                 only=vd.PLANT_BOUNDS)
    assert v['held'] is True and set(v['bounds']) == {'final_position_error', 'rotor_saturation'}
    assert v['not_judged'] == ['time_below_threshold']
    assert vd.describe(v) == 'done (time below threshold: not judged)'


def _params(**section) -> dict:
    return {vd.SECTION: {'ros__parameters': {**vd.asdict(DEFAULTS), **section}}}


def test_bounds_refused_below_the_planners_terminal_tolerance_or_outside_their_range():
    from isac_planner.options import PlannerOptions
    tol = PlannerOptions().terminal_tol_m
    assert tol == 0.5
    assert vd.bounds_from_params(_params(flight_tolerance_m=tol)).flight_tolerance_m == tol
    with pytest.raises(vd.VerdictError, match='flight_tolerance_m 0.3 m is below .*terminal_tol_m 0.5 m'):
        vd.bounds_from_params(_params(flight_tolerance_m=0.3))
    with pytest.raises(vd.VerdictError, match=r'max_saturation_fraction must be in \[0, 1\]'):
        vd.bounds_from_params(_params(max_saturation_fraction=1.5))
    with pytest.raises(vd.VerdictError, match='max_below_threshold_fraction must be a finite number'):
        vd.bounds_from_params(_params(max_below_threshold_fraction=float('inf')))
    with pytest.raises(vd.VerdictError, match='no `isac_mission: ros__parameters:` section'):
        vd.bounds_from_params({'plant': {'ros__parameters': {}}})


def test_mission_refuses_a_tolerance_below_terminal_tol_before_anything_starts(tmp_path, capsys):
    p = tmp_path / 'tight.yaml'
    p.write_text(yaml.safe_dump({vd.SECTION: {'ros__parameters': {'flight_tolerance_m': 0.3}}}))
    out = tmp_path / 'x'
    code = mission_main(['--scenario', 'quick', '--params', str(p), '--out', str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert err[0].startswith(f'isac mission: error: params file {p}: isac_mission.flight_tolerance_m 0.3 m')
    assert not out.exists()


def test_a_flown_cell_is_ok_or_has_violations_by_its_metrics_verdict(tmp_path):
    m = tmp_path / 'metrics.json'
    m.write_text(json.dumps({'verdict': vd.judge(flight(), DEFAULTS)}))
    assert flown_status(m) == ('ok', '')
    m.write_text(json.dumps({'verdict': vd.judge(flight(final=3.0), DEFAULTS)}))
    assert flown_status(m) == ('violations', 'completed with violations: final position error 3 m vs allowed 1 m')


def _row(seed: int, status: str, verdict, final: float) -> dict:
    row = {'scheme': 'P1', 'beam_mode': 'planned', 'disturbance': 'storm', 'seed': seed, 'status': status,
           'verdict': verdict}
    from isac_tools.study import METRICS
    row.update({k: 0.0 for k in METRICS})
    row['final_position_error_m'] = final
    return row


def test_study_counts_violation_cells_apart_from_the_ok_ones():
    rows = [_row(0, 'ok', 'held', 0.4), _row(1, 'violations', 'violated', 40.0),
            _row(2, 'cached', 'violated', 30.0), _row(3, 'cached', 'held', 0.6), _row(4, 'failed', None, None)]
    (s,) = summary(rows)
    assert (s['cells'], s['ok'], s['violations']) == (5, 2, 2)
    # the statistics describe every flown cell, the ones that missed their bounds included
    assert s['final_position_error_m']['max'] == 40.0 and s['final_position_error_m']['min'] == 0.4
    said = []
    assert report_written(said.append, [], rows) == 1   # a failed cell fails the study; a violation does not
    assert said[-1].endswith('of 5 cells 2 ok, 2 completed with violations, 1 failed')
    assert report_written(said.append, [], rows[:4]) == 0


def _svg_text(draw, rows, path) -> str:
    import matplotlib
    with matplotlib.rc_context({'svg.fonttype': 'none'}):   # text kept as text in the SVG
        draw(rows, path)
    return path.with_suffix('.svg').read_text()


def test_study_and_sweep_figures_mark_the_violation_cells(tmp_path):
    from isac_tools import study, sweep
    rows = [_row(0, 'ok', 'held', 0.4), _row(1, 'violations', 'violated', 40.0)]
    for r in rows:
        r.update(actual_avg_rate=20.0 + r['seed'], time_below_threshold_s=0.1 * r['seed'],
                 planned_avg_rate=25.0, theta_th_dbm=-40.0 + r['seed'], min_gain_margin_db=1.0)
    label = 'completed with violations'
    for draw in (study.plot_box, study.plot_scatter, sweep.plot):
        assert label in _svg_text(draw, rows, tmp_path / f'{draw.__module__}_{draw.__name__}.png'), draw
    assert label not in _svg_text(study.plot_scatter, rows[:1], tmp_path / 'held_only.png')
