"""`isac mission`'s params merge: an option sets its parameter only when given, a params file's
value otherwise stays, two different explicit values are refused.  Mission.prepare writes
OUT/params.yaml (what the nodes are started with) and starts nothing."""
from pathlib import Path

import pytest
import yaml

from isac_bringup.mission import Mission, MissionError, parse_args


def prepared(tmp_path: Path, args: list[str], params: dict | None = None) -> dict:
    out = tmp_path / f'out{len(list(tmp_path.iterdir()))}'
    extra = []
    if params is not None:
        p = tmp_path / f'p{len(list(tmp_path.iterdir()))}.yaml'
        p.write_text(yaml.safe_dump(params))
        extra = ['--params', str(p)]
    Mission(parse_args(['--scenario', 'quick', '--out', str(out), *args, *extra])).prepare()
    return yaml.safe_load((out / 'params.yaml').read_text())


def test_a_params_file_seed_is_not_replaced_by_the_option_default(tmp_path):
    seed11 = {'plant': {'ros__parameters': {'seed': 11}}}
    assert prepared(tmp_path, [], seed11)['plant']['ros__parameters']['seed'] == 11
    assert prepared(tmp_path, ['--seed', '11'], seed11)['plant']['ros__parameters']['seed'] == 11  # same: fine
    assert prepared(tmp_path, ['--seed', '3'])['plant']['ros__parameters']['seed'] == 3
    assert prepared(tmp_path, [])['plant']['ros__parameters']['seed'] == 0      # the defaults file's
    with pytest.raises(MissionError, match=r'--seed 3 conflicts with plant.seed: 11 in the params file'):
        prepared(tmp_path, ['--seed', '3'], seed11)


def test_the_params_file_scheme_and_beam_mode_stay_unless_an_option_is_given(tmp_path):
    body = {'planner': {'ros__parameters': {'scheme': 'P1'}},
            'isac_beamformer': {'ros__parameters': {'beam_mode': 'online'}}}
    p = prepared(tmp_path, [], body)
    assert p['planner']['ros__parameters']['scheme'] == 'P1'
    assert p['isac_beamformer']['ros__parameters']['beam_mode'] == 'online'
    assert prepared(tmp_path, ['--scheme', 'P0'])['planner']['ros__parameters']['scheme'] == 'P0'
    with pytest.raises(MissionError, match='--beam-mode planned conflicts with isac_beamformer.beam_mode'):
        prepared(tmp_path, ['--beam-mode', 'planned'], body)


def test_online_refuses_a_params_file_that_sets_its_parameters_otherwise(tmp_path):
    with pytest.raises(MissionError, match='--online sets receding conflicts with planner.replan'):
        prepared(tmp_path, ['--online', '--scheme', 'P1'], {'planner': {'ros__parameters': {'replan': 'off'}}})


def test_the_default_out_names_the_scheme_of_the_params_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / 'p.yaml').write_text(yaml.safe_dump({'planner': {'ros__parameters': {'scheme': 'P1'}}}))
    m = Mission(parse_args(['--scenario', 'quick', '--params', 'p.yaml']))
    m.prepare()
    assert m.out.name.startswith('mission-P1-') and (m.out / 'params.yaml').is_file()


def test_the_world_node_takes_the_mission_seed_and_world(tmp_path):
    """One mission seed: --seed (or the params file's plant.seed) is the world node's too, unless the
    params file gives the world its own; --world sets isac_world.world; the provenance names it."""
    world = lambda p: p['isac_world']['ros__parameters']  # noqa: E731
    p = prepared(tmp_path, ['--seed', '1234', '--world', 'drive'])
    assert (world(p)['seed'], world(p)['world']) == (1234, 'drive') and p['plant']['ros__parameters']['seed'] == 1234
    assert world(prepared(tmp_path, [], {'plant': {'ros__parameters': {'seed': 11}}}))['seed'] == 11
    with pytest.raises(MissionError, match='--seed 2 conflicts with isac_world.seed: 5'):
        prepared(tmp_path, ['--seed', '2'], {'isac_world': {'ros__parameters': {'seed': 5}}})
    own = prepared(tmp_path, [], {'isac_world': {'ros__parameters': {'seed': 5}}})
    assert world(own)['seed'] == 5 and own['plant']['ros__parameters']['seed'] == 0
    assert world(prepared(tmp_path, []))['world'] == 'static'       # the paper's world by default
    out = tmp_path / 'prov'
    Mission(parse_args(['--scenario', 'quick', '--out', str(out), '--world', 'churn'])).prepare()
    assert yaml.safe_load((out / 'provenance.yaml').read_text())['record']['world_profile'] == 'churn'
