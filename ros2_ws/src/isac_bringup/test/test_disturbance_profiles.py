"""Disturbance profiles as data and the cell configuration of sweeps/studies (no ROS graph)."""
from pathlib import Path

import numpy as np
import pytest
import yaml

from isac_bringup import disturbances as dp
from isac_tools.cells import CellConfig, pack, unpack
from isac_bringup.mission import Mission, MissionError, main as mission_main, parse_args

CONFIG = Path(__file__).resolve().parents[1] / 'config'


def _raw_profiles() -> dict:
    return yaml.safe_load((CONFIG / 'disturbances.yaml').read_text())['profiles']


def test_shipped_profiles_set_every_plant_disturbance_parameter():
    plant_defaults = yaml.safe_load((CONFIG / 'mission.yaml').read_text())['plant']['ros__parameters']
    profiles = dp.load_profiles(CONFIG / 'disturbances.yaml')
    assert {'calm', 'breeze', 'gale'} <= set(profiles)
    for name, body in _raw_profiles().items():
        params = profiles[name].plant_params()
        # exactly the plant's disturbance parameters, each one the plant declares
        assert set(params) == set(dp.PLANT_KEYS) and set(params) <= set(plant_defaults)
        for key in dp.PLANT_KEYS:
            expected = (body or {}).get(key, plant_defaults[key])   # omitted: the plant's default (off)
            assert params[key] == pytest.approx(expected), (name, key)
    assert all(v in (0.0, 2.0, [0.0, 0.0]) for v in profiles['calm'].plant_params().values())
    gale, breeze = profiles['gale'].plant_params(), profiles['breeze'].plant_params()
    assert np.hypot(*gale['wind_force_n']) > np.hypot(*breeze['wind_force_n']) and gale['motor_tau_s'] > 0


def test_storm_profile_is_the_measured_wind_of_issue_27():
    """storm: exactly the plant parameters of the measurement it names (wind [14, -10] N, gusts
    6 N / 1 s), and nothing else: no odometry noise, no motor lag."""
    storm = dp.load_profiles(CONFIG / 'disturbances.yaml')['storm'].plant_params()
    assert storm == {'wind_force_n': [14.0, -10.0], 'gust_std_n': 6.0, 'gust_tau_s': 1.0,
                     'odom_pos_std_m': 0.0, 'odom_vel_std_mps': 0.0, 'motor_tau_s': 0.0}
    gale = dp.resolve('gale').plant_params()
    assert np.hypot(*storm['wind_force_n']) > np.hypot(*gale['wind_force_n'])


def test_profile_and_seed_fix_the_disturbance_sequence():
    from uav_dynamics_sim.disturbances import DisturbanceProcess
    gale = dp.resolve('gale')

    def forces(seed: int) -> np.ndarray:
        proc = DisturbanceProcess(gale.model(seed), 3.0)
        out = []
        for _ in range(200):
            proc.step(1e-3, np.zeros(3))
            out.append(np.concatenate([proc.xdot_extra[2:4], proc.measure(np.zeros(10))]))
        return np.array(out)

    a, b, c = forces(3), forces(3), forces(4)
    assert np.array_equal(a, b)          # same profile, same seed: the same flight disturbance
    assert not np.allclose(a, c)         # another seed: other gusts
    assert gale.model(3).wind_force_n == (12.0, -9.0)


def test_bad_profiles_are_one_line_errors(tmp_path):
    with pytest.raises(dp.DisturbanceError, match="unknown disturbance profile 'hurricane'.*gale"):
        dp.resolve('hurricane')
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump({'gust_std_n': -1.0}))
    with pytest.raises(dp.DisturbanceError, match='gust_std_n'):
        dp.resolve(str(bad))
    bad.write_text(yaml.safe_dump({'odom_att_std_rad': 0.1}))   # in the model, not a plant parameter
    with pytest.raises(dp.DisturbanceError, match="unknown key 'odom_att_std_rad'"):
        dp.resolve(str(bad))
    one = tmp_path / 'mine.yaml'
    one.write_text(yaml.safe_dump({'wind_force_n': [1.0, 2.0], 'description': 'mine'}))
    prof = dp.resolve(str(one))
    assert prof.name == 'mine' and prof.plant_params()['wind_force_n'] == [1.0, 2.0]
    assert prof.plant_params()['gust_std_n'] == 0.0


def test_mission_disturbance_option_writes_the_profile_into_the_plant_params(tmp_path):
    out = tmp_path / 'm'
    args = parse_args(['--scheme', 'P1', '--scenario', 'quick', '--disturbance', 'gale', '--seed', '7',
                       '--out', str(out)])
    Mission(args).prepare()   # writes OUT/params.yaml, starts nothing
    plant = yaml.safe_load((out / 'params.yaml').read_text())['plant']['ros__parameters']
    gale = _raw_profiles()['gale']
    assert plant['seed'] == 7
    for key in dp.PLANT_KEYS:
        assert plant[key] == pytest.approx(gale[key]), key
    # the provenance the recorder will store names the profile, the seed and the files it attaches
    import hashlib
    request = yaml.safe_load((out / 'provenance.yaml').read_text())
    record = request['record']
    assert (record['disturbance_profile'], record['seed'], record['scenario']) == ('gale', '7', 'quick')
    assert record['params_sha256'] == hashlib.sha256((out / 'params.yaml').read_bytes()).hexdigest()
    assert '--disturbance gale' in record['command_line']
    assert request['attach'] == [str((out / n).resolve()) for n in ('scenario.yaml', 'params.yaml')]
    assert yaml.safe_load((out / 'params.yaml').read_text())['recorder']['ros__parameters']['provenance'] == \
        str((out / 'provenance.yaml').resolve())
    # a params file that sets a value of the profile otherwise: two explicit values, refused
    p = tmp_path / 'p.yaml'
    p.write_text(yaml.safe_dump({'plant': {'ros__parameters': {'gust_std_n': 0.5}}}))
    args = parse_args(['--scenario', 'quick', '--params', str(p), '--disturbance', 'calm', '--out', str(tmp_path / 'n')])
    with pytest.raises(MissionError, match=r'--disturbance calm sets 0.0 conflicts with plant.gust_std_n: 0.5'):
        Mission(args).prepare()
    assert not (tmp_path / 'n').exists()
    # the same value in both: no conflict
    p.write_text(yaml.safe_dump({'plant': {'ros__parameters': {'gust_std_n': 0.0}}}))
    Mission(parse_args(['--scenario', 'quick', '--params', str(p), '--disturbance', 'calm',
                        '--out', str(tmp_path / 'n')])).prepare()


def test_mission_refuses_an_unknown_profile(tmp_path, capsys):
    code = mission_main(['--scenario', 'quick', '--disturbance', 'nope', '--out', str(tmp_path / 'x')])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith('isac mission: error: unknown disturbance profile')
    assert not (tmp_path / 'x').exists()


def _config(**kw) -> CellConfig:
    base = dict(name='c', scheme='P1', scenario={'name': 'quick', 'v_max': 30.0}, theta_th_dbm=-25.0,
                beam_mode='planned', params=None, disturbance=dp.resolve('gale').to_dict(), seed=3, commit='abc')
    base.update(kw)
    return CellConfig(**base)


def test_cell_key_covers_the_configuration_commit_and_seed():
    ref = _config().key
    # what does not change the result does not change the key
    assert _config(name='other', timeout_s=5.0, labels={'x': 1}).key == ref
    # everything that does, does
    changed = [_config(seed=4), _config(commit='abd'), _config(scheme='P2'), _config(theta_th_dbm=-24.0),
               _config(beam_mode='online'), _config(fly_infeasible=True), _config(disturbance=dp.resolve('breeze').to_dict()),
               _config(params={'planner': {'ros__parameters': {'sqp_maxiter': 5}}}),
               _config(scenario={'name': 'quick', 'v_max': 29.0})]
    keys = [c.key for c in changed]
    assert ref not in keys and len(set(keys)) == len(keys)


def test_cell_mission_arguments_carry_the_inputs_as_files(tmp_path):
    cfg = _config(params={'planner': {'ros__parameters': {'sqp_maxiter': 5}}})
    args = cfg.mission_args(tmp_path)
    assert args.count('--no-figures') == 1     # a cell's figure data, nothing drawn (the study's own: every format)
    rest = [a for a in args if a != '--no-figures']
    opt = dict(zip(rest[::2], rest[1::2]))
    assert opt['--scheme'] == 'P1' and opt['--seed'] == '3' and float(opt['--theta-th-dbm']) == -25.0
    assert yaml.safe_load(Path(opt['--scenario']).read_text()) == cfg.scenario
    assert yaml.safe_load(Path(opt['--params']).read_text()) == cfg.params
    assert dp.resolve(opt['--disturbance']).plant_params() == dp.resolve('gale').plant_params()
    assert '--figure-formats' not in opt


def test_pack_unpack_round_trip(tmp_path):
    src = tmp_path / 'src'
    (src / 'bag').mkdir(parents=True)
    (src / 'metrics.json').write_text('{"a": 1}')
    blob = bytes(range(256)) * 100
    (src / 'bag' / 'x.mcap').write_bytes(blob)
    dst = tmp_path / 'dst'
    unpack(pack(src), dst)
    assert (dst / 'metrics.json').read_text() == '{"a": 1}' and (dst / 'bag' / 'x.mcap').read_bytes() == blob
