"""Scenario loading and validation (paper Section IV / Table II values)."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from isac_common.scenario import SCENARIO_DIR, ScenarioError, load_scenario, scenario_from_dict


def _paper_dict() -> dict:
    return yaml.safe_load((SCENARIO_DIR / 'paper.yaml').read_text())


def test_paper_values() -> None:
    s = load_scenario('paper')
    assert (s.altitude, s.num_antennas, s.p_max_w, s.path_loss_exponent, s.v_max) == (100, 12, 0.5, 2, 30)
    assert s.beta0 == pytest.approx(1e-6) and s.noise_power_w == pytest.approx(1e-14)
    assert s.users.shape == (8, 2) and np.allclose(s.users[3], [470, 275])
    assert s.targets.shape == (18, 2)
    assert np.allclose(np.unique(s.targets[:, 0]), np.arange(460, 541, 16))
    assert np.allclose(np.unique(s.targets[:, 1]), [590, 600, 610])
    assert np.allclose(s.targets.mean(axis=0), [500, 600])
    assert np.allclose(s.gain_thresholds_w, 1e-7)
    assert np.allclose(s.start, [450, 525]) and np.allclose(s.goal, [550, 525])
    assert (s.horizon_s, s.num_slots) == (30, 60)
    assert np.allclose(s.initial_state_6dof[4:7], [0.67638, -0.001, -0.26295])
    assert np.allclose(s.initial_state_3dof, [450, 525, -12, -27.4955])
    vp = s.vehicle_params()
    assert vp.mass == 3.0 and vp.k_dz == 0.2


def test_quick_and_path(tmp_path: Path) -> None:
    q = load_scenario('quick')
    assert (q.horizon_s, q.num_slots) == (10, 10) and q.targets.shape == (18, 2)
    p = tmp_path / 'mine.yaml'
    p.write_text(yaml.safe_dump(_paper_dict()))
    assert load_scenario(p).num_users == 8
    assert load_scenario(str(p)).name == 'paper'


def test_with_threshold_and_roundtrip() -> None:
    s = load_scenario('paper')
    t = s.with_threshold(1e-4)
    assert np.allclose(t.gain_thresholds_w, 1e-4) and np.allclose(s.gain_thresholds_w, 1e-7)
    r = scenario_from_dict(s.to_dict())
    assert np.allclose(r.users, s.users) and r.noise_power_w == s.noise_power_w
    with pytest.raises(ScenarioError):
        s.with_threshold(-1.0)


@pytest.mark.parametrize('key,value', [
    ('p_max_w', -0.5), ('p_max_w', 'big'), ('users', []), ('user_weights', [1, 1]),
    ('num_antennas', 2.5), ('targets', [[1, 2, 3]]), ('gain_threshold_dbm', [-40, -40]),
    ('start', [1, 2, 3]), ('horizon_s', 0), ('altitude', True), ('vehicle', {'mass': 'heavy'}),
    ('bogus_key', 1),
])
def test_validation_names_field(key: str, value: object) -> None:
    d = _paper_dict()
    d[key] = value
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(d)
    assert err.value.field == key
    assert key in str(err.value)


def test_missing_field_and_file() -> None:
    d = _paper_dict()
    del d['goal']
    with pytest.raises(ScenarioError, match='goal'):
        scenario_from_dict(d)
    with pytest.raises(ScenarioError, match='no such'):
        load_scenario('/nonexistent/scenario.yaml')
    with pytest.raises(ScenarioError):
        load_scenario('not_a_shipped_name')
