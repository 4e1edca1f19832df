"""Schemes as plugins (issue 24 item 1): the registry of isac_planner.schemes reads the entry points
of group ``isac.schemes`` -- the product's P0/P1/P2 from the installed isac_planner metadata, and a
scheme of a test-only distribution (tests/helpers/toy_scheme.py plus a dist-info written here) with
no edit to the product: listed by ``isac mission --help``, planned by the planner API (the toy's own
initial guess is what Algorithm 1 starts from), drawn in its own plot style, refused by
``--online``.  Unknown schemes and a plugin that fails to load are refused in one line (exit 2)."""
from __future__ import annotations

import importlib
import importlib.metadata
import json
import os
import subprocess
from pathlib import Path

import pytest

from graph import ISAC, ROOT

PRODUCT = {'P0': 'isac_planner.schemes.p0:SPEC', 'P1': 'isac_planner.schemes.p1:SPEC',
           'P2': 'isac_planner.schemes.p2:SPEC'}


def test_the_products_schemes_are_the_installed_packages_entry_points() -> None:
    from isac_common.scenario import load_scenario
    from isac_planner import schemes
    dist = importlib.metadata.distribution('isac_planner')      # the colcon-built package's metadata
    assert {ep.name: ep.value for ep in dist.entry_points if ep.group == 'isac.schemes'} == PRODUCT
    assert schemes.names() == ('P0', 'P1', 'P2')
    for name, value in PRODUCT.items():
        module, attr = value.split(':')
        assert schemes.get(name) is getattr(importlib.import_module(module), attr)
        assert schemes.get(name).name == name
    scn = load_scenario('quick')
    for name, model, nx, x0 in (('P1', '3dof', 4, scn.initial_state_3dof), ('P2', '6dof', 10, scn.initial_state_6dof)):
        m, x = schemes.get(name).vehicle(scn)
        assert (m.name, m.nx) == (model, nx) and list(x) == list(x0)
    assert schemes.get('P0').model is None and schemes.get('P0').replan is None
    with pytest.raises(schemes.SchemeError, match="scheme 'P0' has no vehicle model"):
        schemes.get('P0').vehicle(scn)


def test_an_unknown_scheme_is_refused_in_one_line(tmp_path: Path) -> None:
    from isac_planner import plan, schemes
    from isac_planner.replan_session import ReplanSettings, check_planner_config
    msg = "unknown scheme 'P9' (known: P0, P1, P2)"
    with pytest.raises(schemes.SchemeError) as exc:
        plan('quick', 'P9')
    assert str(exc.value) == msg
    with pytest.raises(ValueError) as exc:
        check_planner_config('P9', 'off', ReplanSettings())
    assert str(exc.value) == msg
    for prog, args in (('mission', ['--scheme', 'P9', '--scenario', 'quick', '--out', str(tmp_path / 'm')]),
                       ('sweep', ['--schemes', 'P1', 'P9', '--scenario', 'quick', '--out', str(tmp_path / 'w')]),
                       ('study', ['--schemes', 'P9', '--scenario', 'quick', '--out', str(tmp_path / 's')])):
        r = subprocess.run([ISAC, prog, *args], capture_output=True, text=True, timeout=300, cwd=str(tmp_path),
                           env=dict(os.environ, ISAC_BOOTSTRAP_QUIET='1'))
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1, (prog, r.returncode, r.stderr[-2000:])
        assert lines[0].startswith(f'isac {prog}: error: ') and msg in lines[0], lines[0]
        assert not any(tmp_path.iterdir()), f'isac {prog} started something: {list(tmp_path.iterdir())}'


@pytest.fixture(scope='module')
def toy_env(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The environment of a process that has the test-only distribution installed (on its path)."""
    import toy_scheme                                       # tests/helpers is on the path (conftest.py)
    from plugin_site import env_with
    site = tmp_path_factory.mktemp('toy-site')
    toy_scheme.write_distribution(site)
    return env_with(site)


def test_the_registry_and_the_mission_cli_list_a_scheme_of_another_distribution(toy_env: dict, tmp_path: Path) -> None:
    r = subprocess.run([ISAC, 'mission', '--help'], capture_output=True, text=True, timeout=300, env=toy_env)
    assert r.returncode == 0, r.stderr
    assert '{BROKEN,P0,P1,P2,TOY}' in r.stdout, r.stdout     # the choices: metadata only, nothing imported
    # the product itself still sees only its own three (the toy is on no path of this process)
    from isac_planner import schemes
    assert 'TOY' not in schemes.names()
    # --online needs a scheme that replans: TOY is refused before anything starts, naming those that do
    r = subprocess.run([ISAC, 'mission', '--scheme', 'TOY', '--online', '--scenario', 'quick', '--out',
                        str(tmp_path / 'm')], capture_output=True, text=True, timeout=300, env=toy_env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0] == ('isac mission: error: --online replans a dynamic plan: use --scheme P1 or P2 '
                        '(TOY cannot replan)'), lines[0]
    assert not (tmp_path / 'm').exists()


def test_a_plugin_that_fails_to_load_is_refused_in_one_line(toy_env: dict, tmp_path: Path) -> None:
    r = subprocess.run([ISAC, 'mission', '--scheme', 'BROKEN', '--scenario', 'quick', '--out', str(tmp_path / 'm')],
                       capture_output=True, text=True, timeout=300, env=toy_env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0] == ("isac mission: error: planner.scheme: scheme 'BROKEN': its plugin toy_broken_scheme:SPEC "
                        'failed to load: ImportError: toy_broken_scheme needs a library that is not installed'), lines[0]
    assert not (tmp_path / 'm').exists()


PLAN_TOY = r'''
import json, sys
import numpy as np
from isac_common.scenario import load_scenario
from isac_planner import PlannerOptions, plan, schemes
from isac_analysis.figstyle import PALETTE, scheme_draw_order, scheme_label, scheme_style
import toy_scheme

scn = load_scenario('quick')
res = plan(scn, 'TOY', PlannerOptions(max_outer_iterations=1, p0_maxiter=5, beamform_workers=1))
try:
    schemes.get('BROKEN')
    broken = None
except schemes.SchemeError as exc:
    broken = str(exc)
print(json.dumps(dict(
    names=schemes.names(), spec_is_the_modules=schemes.get('TOY') is toy_scheme.SPEC, scheme=res.scheme,
    first_log=res.info['log'][0], nit=res.nit, avg_rate=res.avg_rate,
    start=np.asarray(res.waypoints[0]).tolist(), goal=np.asarray(res.waypoints[-1]).tolist(),
    scn_start=np.asarray(scn.start).tolist(), scn_goal=np.asarray(scn.goal).tolist(),
    style=list(scheme_style('TOY')), purple=PALETTE['purple'], label=scheme_label('TOY'),
    order=[scheme_draw_order(n) for n in ('P2', 'P1', 'P0', 'TOY')], broken=broken,
    p1_still=schemes.get('P1').name)))
'''


def test_planning_with_a_scheme_of_another_distribution_runs_its_callable(toy_env: dict) -> None:
    r = subprocess.run([ISAC, 'exec', 'python', '-c', PLAN_TOY], capture_output=True, text=True, timeout=900,
                       env=toy_env, cwd=str(ROOT))
    assert r.returncode == 0, r.stderr[-3000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out['names'] == ['BROKEN', 'P0', 'P1', 'P2', 'TOY'] and out['spec_is_the_modules']
    # Algorithm 1 ran the toy's scheme: its own initial guess (log line 0), its name on the result
    assert out['scheme'] == 'TOY' and out['first_log'] == 'toy initial waypoints: the straight line p_I -> p_F'
    assert out['nit'] == 1 and out['avg_rate'] > 0.0
    assert out['start'] == out['scn_start'] and out['goal'] == out['scn_goal']   # q_0 = p_I, q_P = p_F (22c-d)
    # the figures draw it in its spec's style, the palette's purple, above the product's three
    assert out['style'] == [out['purple'], 'D', ':'] and out['label'] == 'toy'
    assert out['order'] == [0, 1, 2, 5]
    # a broken plugin beside it: one line naming it, and nothing else is disturbed
    assert out['broken'] == ("scheme 'BROKEN': its plugin toy_broken_scheme:SPEC failed to load: "
                             'ImportError: toy_broken_scheme needs a library that is not installed')
    assert out['p1_still'] == 'P1'


def test_the_figures_draw_the_products_schemes_in_their_spec_styles(tmp_path: Path) -> None:
    from isac_analysis.figstyle import scheme_draw_order, scheme_label, scheme_style
    from isac_tools.sweep import plot
    # the look the figures had before the styles moved into the specs (Okabe-Ito hex codes)
    assert scheme_style('P0') == ('#D55E00', 'o', '-')
    assert scheme_style('P1') == ('#0072B2', 's', '--')
    assert scheme_style('P2') == ('#009E73', '^', '-.')
    assert scheme_style('OLD') is None and scheme_label('OLD') == 'OLD'    # a run of a scheme not installed here
    assert scheme_draw_order('P2') < scheme_draw_order('P1') < scheme_draw_order('P0') < scheme_draw_order('OLD')
    rows = [dict(scheme=s, theta_th_dbm=t, planned_avg_rate=r, actual_avg_rate=r - 0.5, min_gain_margin_db=0.1)
            for s, r0 in (('P0', 20.0), ('P1', 25.0), ('OLD', 22.0)) for t, r in ((-30.0, r0), (-20.0, r0 - 2))]
    plot(rows, tmp_path / 'fig9.png')
    svg = (tmp_path / 'fig9.svg').read_text().lower()
    assert '#d55e00' in svg and '#0072b2' in svg and '#009e73' not in svg      # P0, P1 drawn; no P2 row
    for text in ('P0 planned', 'P1 actual', 'OLD planned'):
        assert text in (tmp_path / 'fig9.svg').read_text(), text
