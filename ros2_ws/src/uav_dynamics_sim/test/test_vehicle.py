import dataclasses
import math

import numpy as np
import pytest

from isac_common.vehicle import VehicleParams


def test_table_ii_defaults():
    p = VehicleParams()
    assert (p.mass, p.g, p.arm_length, p.k_p, p.k_m) == (3.0, 9.8, 0.3, 4.848e-5, 8.891e-7)
    assert (p.k_d, p.k_dx, p.k_dy, p.k_dz) == (0.11, 0.11, 0.11, 0.2)
    assert (p.k_dmx, p.k_dmy, p.k_dmz, p.i_m) == (1.6e-2, 1.6e-2, 0.1, 8.02e-4)
    assert (p.i_xx, p.i_yy, p.i_zz) == (4.29e-2, 4.29e-2, 7.703e-2)
    assert p.u_max == (1e5, 1e5, 2e5)
    assert p.chi_max == math.pi / 4 and p.integration_step_s == 0.01
    assert p.l == p.arm_length


def test_round_trip_and_override():
    p = VehicleParams.from_dict({'mass': 2, 'u_max': [1, 2, 3]})
    assert p.mass == 2.0 and isinstance(p.mass, float) and p.u_max == (1.0, 2.0, 3.0)
    assert VehicleParams.from_dict(p.to_dict()) == p
    assert VehicleParams.from_dict({'mass': np.float64(2.5)}).mass == 2.5


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'mass'"):
        VehicleParams().mass = 1.0


@pytest.mark.parametrize('d, field', [
    ({'massa': 3.0}, 'massa'),
    ({'mass': -1.0}, 'mass'),
    ({'mass': 0.0}, 'mass'),
    ({'mass': 'heavy'}, 'mass'),
    ({'mass': True}, 'mass'),
    ({'k_dx': -0.1}, 'k_dx'),
    ({'i_xx': float('nan')}, 'i_xx'),
    ({'u_max': [1, 2]}, 'u_max'),
    ({'u_max': [1, -2, 3]}, 'u_max'),
    ({'u_max': 5}, 'u_max'),
    ({'chi_max': 2.0}, 'chi_max'),
    ({'integration_step_s': 0}, 'integration_step_s'),
])
def test_validation_errors_name_the_field(d, field):
    with pytest.raises(ValueError) as ei:
        VehicleParams.from_dict(d)
    msg = str(ei.value)
    assert field in msg and '\n' not in msg


def test_from_yaml(tmp_path):
    f = tmp_path / 'v.yaml'
    f.write_text('vehicle:\n  mass: 4.0\n  u_max: [1.0e5, 1.0e5, 1.5e5]\n')
    p = VehicleParams.from_yaml(f, key='vehicle')
    assert p.mass == 4.0 and p.u_max == (1e5, 1e5, 1.5e5)
    f.write_text('mass: 4.0\nbogus: 1\n')
    with pytest.raises(ValueError, match='bogus'):
        VehicleParams.from_yaml(f)


def test_yaml_exponent_without_sign_is_accepted(tmp_path):
    # PyYAML reads 2e5 as the string '2e5'; the field must still load as a number.
    f = tmp_path / 'v.yaml'
    f.write_text('u_max: [1e5, 1.0e5, 2e5]\nmass: 3\n')
    assert VehicleParams.from_yaml(f).u_max == (1e5, 1e5, 2e5)
