"""Vehicle models as plugins (issue 24 item 1): the registry of uav_dynamics_sim.vehicle_models reads
the entry points of group ``isac.vehicle_models`` -- the product's 3dof / 6dof from the installed
uav_dynamics_sim metadata, and a model of a test-only distribution (tests/helpers/toy_vehicle.py
plus a dist-info written here, declaring the model and a scheme TOYV that flies it) with no edit
to the product: a quick mission plans with it, records its profile (the registered models' sizes
check it), flies it to p_F, and the recorded plan is checked against the test's own integration
of the toy's equations.  A model id registered nowhere is refused in one line (exit 2)."""
from __future__ import annotations

import importlib.metadata
import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml

from graph import ISAC

PRODUCT = {'3dof': 'uav_dynamics_sim.vehicle_models.three_dof:SPEC',
           '6dof': 'uav_dynamics_sim.vehicle_models.six_dof:SPEC'}


def test_the_products_models_are_the_installed_packages_entry_points() -> None:
    from uav_dynamics_sim import vehicle_models
    from uav_dynamics_sim.models import SixDofModel, ThreeDofModel
    dist = importlib.metadata.distribution('uav_dynamics_sim')      # the colcon-built package's metadata
    assert {ep.name: ep.value for ep in dist.entry_points if ep.group == 'isac.vehicle_models'} == PRODUCT
    assert vehicle_models.ids() == ('3dof', '6dof')
    three, six = vehicle_models.get('3dof'), vehicle_models.get('6dof')
    # the layouts of (13) and (33)/(34), as the paper writes them
    assert (three.state, three.controls) == (('x', 'y', 'vx', 'vy'), ('chi', 'delta'))
    assert six.state == ('x', 'y', 'vx', 'vy', 'roll', 'pitch', 'yaw', 'roll_rate', 'pitch_rate', 'yaw_rate')
    assert six.controls == ('u1', 'u2', 'u3')
    assert type(vehicle_models.make_model('3dof')) is ThreeDofModel and type(vehicle_models.make_model('6dof')) is SixDofModel
    assert (three.plant_state, six.plant_state, three.tilt_control, six.tilt_control) == (False, True, 0, None)
    assert vehicle_models.profile_sizes() == {'3dof': (2, 4), '6dof': (3, 10)}
    # the 6-DoF state of an odometry measurement, by name; the 3-DoF one drops the attitude
    x = six.state_from_measurement([1, 2], [3, 4], [0.1, 0.2, 0.3], [0.4, 0.5, 0.6])
    assert x.tolist() == [1, 2, 3, 4, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    assert three.state_from_measurement([1, 2], [3, 4], [0.1, 0.2, 0.3]).tolist() == [1, 2, 3, 4]


def test_an_unknown_model_is_refused_in_one_line() -> None:
    from types import SimpleNamespace as NS
    from isac_common import validation
    from uav_dynamics_sim import vehicle_models
    from uav_dynamics_sim.conversions import validate_profile
    with pytest.raises(vehicle_models.VehicleModelError) as exc:
        vehicle_models.get('toy-pm')           # installed in the toy's processes only
    assert str(exc.value) == "unknown vehicle model 'toy-pm' (known: 3dof, 6dof)"
    prof = NS(model='toy-pm', slot_times=[0.0, 1.0], num_controls=2, values=[0.0, 0.0], initial_state=[0.0] * 4,
              integration_step_s=0.01)
    with pytest.raises(validation.MessageError, match=r"unknown model 'toy-pm' \(known: 3dof, 6dof, none\)"):
        validation.control_profile(prof, models=vehicle_models.profile_sizes())
    assert validate_profile(prof) == ("control profile model 'toy-pm' is not 'none' nor a vehicle model: "
                                      "unknown vehicle model 'toy-pm' (known: 3dof, 6dof)")


@pytest.fixture(scope='module')
def toy_env(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The environment of a process that has the test-only distribution installed (on its path)."""
    import toy_vehicle                                       # tests/helpers is on the path (conftest.py)
    from plugin_site import env_with
    site = tmp_path_factory.mktemp('toy-vehicle-site')
    toy_vehicle.write_distribution(site)
    return env_with(site)


def test_a_scheme_whose_model_is_registered_nowhere_is_refused_before_anything_starts(toy_env: dict,
                                                                                       tmp_path: Path) -> None:
    r = subprocess.run([ISAC, 'mission', '--scheme', 'TOYX', '--scenario', 'quick', '--out', str(tmp_path / 'm')],
                       capture_output=True, text=True, timeout=300, env=toy_env)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0] == ("isac mission: error: planner.scheme: scheme 'TOYX': unknown vehicle model "
                        "'no-such-model' (known: 3dof, 6dof, toy-pm)"), lines[0]
    assert not (tmp_path / 'm').exists()


def _toy_flight(x0: np.ndarray, controls: np.ndarray, slot_times: np.ndarray, k_d: float, mass: float,
                t_eval: np.ndarray) -> np.ndarray:
    """The toy's equations (tests/helpers/toy_vehicle.py's docstring) integrated here with DOP853,
    slot by slot with the slot's acceleration held: positions at ``t_eval``."""
    from scipy.integrate import solve_ivp
    c = k_d / mass
    out, x = [], np.asarray(x0, float)
    for n, u in enumerate(controls):
        a, b = slot_times[n], slot_times[n + 1]
        ts = t_eval[(t_eval >= a - 1e-9) & (t_eval <= b + 1e-9)]
        sol = solve_ivp(lambda _t, y: [y[2], y[3], u[0] - c * abs(y[2]) * y[2], u[1] - c * abs(y[3]) * y[3]],
                        (a, b), x, method='DOP853', t_eval=ts, rtol=1e-10, atol=1e-9)
        assert sol.success
        out.append(sol.y[:2].T if n == 0 else sol.y[:2].T[1:])
        x = sol.y[:, -1]
    return np.vstack(out)


def test_a_quick_mission_plans_and_flies_a_model_of_another_distribution(toy_env: dict, tmp_path: Path) -> None:
    """``isac mission --scheme TOYV`` (one Algorithm 1 iteration): the planner node plans with the toy
    model, the beamformer and the recorder accept its profile, the plant flies it to p_F; the
    recorded plan is what the toy's equations fly (the test's own integration, not the product's RK4)."""
    from rosbags.highlevel import AnyReader
    from isac_common.scenario import load_scenario
    import toy_vehicle                                      # tests/helpers is on the path (conftest.py)
    from mission_run import fast_params, last_message
    out = tmp_path / 'run'
    # the quick scenario with a 0.025 s RK4 step (40 per slot, not 100): a plugin model without a numba
    # kernel integrates on the numpy reference, ~90 CPU s for one planning iteration at 0.01 s
    d = load_scenario('quick').to_dict()
    d['vehicle']['integration_step_s'] = 0.025
    scenario = tmp_path / 'quick-coarse.yaml'
    scenario.write_text(yaml.safe_dump(d))
    r = subprocess.run([ISAC, 'mission', '--scenario', str(scenario), '--scheme', 'TOYV', '--params', fast_params(tmp_path),
                        '--out', str(out), '--domain', 'auto', '--no-figures'], capture_output=True, text=True, timeout=1500,
                       env=dict(toy_env, PYTHONUNBUFFERED='1', RCUTILS_COLORIZED_OUTPUT='0'))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'flight complete' in r.stdout and 'scheme TOYV' in r.stdout
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['scheme'] == 'TOYV' and metrics['plan_feasible'] is True
    assert metrics['verdict']['held'] is True and metrics['verdict']['status'] == 'done', metrics['verdict']
    with AnyReader([out / 'bag']) as reader:
        # recorded: the recorder's content check (the registered models' sizes) accepted the toy's profile
        prof = last_message(reader, '/isac/plan/control_profile')
        wp = last_message(reader, '/isac/plan/waypoints')
        flight = last_message(reader, '/uav/flight_status')
        first_odom = next(reader.deserialize(raw, c.msgtype) for c, _t, raw in reader.messages(
            connections=[c for c in reader.connections if c.topic == '/uav/odometry']))
    scn = load_scenario(str(scenario))
    vp = scn.vehicle_params()
    start, goal = np.asarray(scn.start, float), np.asarray(scn.goal, float)
    assert (prof.model, prof.num_controls) == ('toy-pm', 2)
    tau = np.asarray(prof.slot_times)
    u = np.asarray(prof.values).reshape(-1, 2)
    x0 = np.asarray(prof.initial_state)
    # the toy's own controls and start: accelerations inside the toy's box, from p_I at (p_F - p_I) / T
    assert u.shape == (len(tau) - 1, 2) and np.abs(u).max() <= toy_vehicle.A_MAX + 1e-9
    np.testing.assert_allclose(x0, np.concatenate([start, (goal - start) / tau[-1]]), atol=1e-12)
    # the plan is what the toy's equations fly: the test's own integration meets the waypoints to
    # the RK4 error, ends at p_F and keeps the speed limit
    t = np.asarray(wp.t)
    pos = np.array([(p.x, p.y) for p in wp.position])
    mine = _toy_flight(x0, u, tau, vp.k_d, vp.mass, t)
    assert mine.shape == pos.shape
    assert np.abs(mine - pos).max() < 1e-4, np.abs(mine - pos).max()     # RK4 error of the 0.025 s step (without the drag: 184 m)
    assert np.linalg.norm(mine[-1] - goal) < 0.1                             # measured 7e-6 m
    speed = np.linalg.norm(np.diff(mine, axis=0), axis=1) / np.diff(t)
    assert speed.max() <= scn.v_max * 1.01
    assert all((a.x, a.y, a.z) == (0.0, 0.0, 0.0) for a in wp.attitude)  # no attitude in the toy's state
    # the plant: a model that is not the plant's state is flown on its waypoints from the plan's own
    # position and velocity; the flight ends at p_F
    p, v = first_odom.pose.pose.position, first_odom.twist.twist.linear
    np.testing.assert_allclose([p.x, p.y, v.x, v.y], x0, atol=1e-9)
    assert flight.state == 'complete' and flight.final_position_error_m < 1.0, flight   # measured 0.11 m
