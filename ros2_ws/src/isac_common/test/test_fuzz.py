"""Property-based fuzzing (hypothesis) of the scenario loader, the file reader and every
message validator: whatever structure or value comes in, the only exception that may come
out is the project's own InputError; what is accepted satisfies what the validator promises.

Messages are duck-typed (the validators read attributes only), with field values drawn from
the domain of each field's ROS type (uint32 counts, float64 with NaN/inf, lists of any
length), which is what a subscriber can receive.

Profiles (conftest.py): ``fast`` (default, CI) 100 examples per test, ``HYPOTHESIS_PROFILE=deep``
10,000. The sensing-task requests of issue 29 are not fuzzed: no such request exists yet."""
from __future__ import annotations

import math
import os
import tempfile
from types import SimpleNamespace as NS

import numpy as np
import yaml
from hypothesis import HealthCheck, example, given, settings, strategies as st

from isac_common import validation
from isac_common.errors import InputError
from isac_common.files import parse_mapping, read_mapping
from isac_common.limits import Limits
from isac_common.scenario import Scenario, load_scenario, scenario_from_dict

# the example count is the profile's (conftest.py: fast 100, HYPOTHESIS_PROFILE=deep 10,000)
FUZZ = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
SMALL = Limits(max_antennas=8, max_users=8, max_targets=16, max_slots=16, max_positions_per_request=16)

floats = st.floats(allow_nan=True, allow_infinity=True)
uint32 = st.one_of(st.integers(0, 12), st.integers(0, 2**32 - 1))
leaves = st.one_of(st.none(), st.booleans(), st.integers(), st.integers(-2**70, 2**70), st.just(10**400), floats,
                   st.text(max_size=8), st.binary(max_size=8))
structures = st.recursive(
    leaves,
    lambda kids: st.one_of(st.lists(kids, max_size=6),
                           st.dictionaries(st.one_of(st.text(max_size=12), st.integers(0, 3)), kids, max_size=6)),
    max_leaves=40)

QUICK = load_scenario('quick').to_dict()
KEYS = sorted(set(QUICK) | {'beta0_db', 'noise_power_dbm', 'gain_threshold_dbm', 'bogus'})


def only_input_errors(fn, *args, **kw):
    try:
        return fn(*args, **kw)
    except InputError as exc:
        assert str(exc) and '\n' not in str(exc)   # one line
        return None


# -- files and scenarios -------------------------------------------------------------------
@FUZZ
@given(structures)
def test_scenario_from_random_structures(data):
    out = only_input_errors(scenario_from_dict, data)
    assert out is None or isinstance(out, Scenario)


@FUZZ
@given(st.sampled_from(KEYS), structures, st.booleans())
def test_scenario_with_one_field_mutated(key, value, drop):
    d = dict(QUICK)
    if drop:
        d.pop(key, None)
    else:
        d[key] = value
    out = only_input_errors(scenario_from_dict, d, 'fuzz.yaml', SMALL)
    if out is not None:   # accepted: every invariant the loader promises holds
        assert out.num_antennas <= SMALL.max_antennas and out.num_slots <= SMALL.max_slots
        for arr in (out.users, out.targets, out.gain_thresholds_w, out.start, out.goal):
            assert np.all(np.isfinite(arr))
        assert out.altitude > 0 and out.p_max_w > 0 and out.horizon_s > 0
        assert out.users.shape == (out.num_users, 2) and out.user_weights.shape == (out.num_users,)
        assert out.gain_thresholds_w.shape == (out.num_targets,)


@FUZZ
@given(st.text(max_size=300))
def test_parse_mapping_random_text(text):
    for fmt in ('yaml', 'json'):
        out = only_input_errors(parse_mapping, text, fmt=fmt, source='fuzz')
        assert out is None or isinstance(out, dict)


@FUZZ
@given(structures)
def test_parse_mapping_of_dumped_structures(data):
    try:
        text = yaml.safe_dump(data)
    except yaml.YAMLError:
        return
    out = only_input_errors(parse_mapping, text, source='fuzz')
    if out is not None:   # accepted: a mapping with string keys and finite floats only
        stack = [out]
        while stack:
            v = stack.pop()
            if isinstance(v, dict):
                assert all(isinstance(k, str) for k in v)
                stack.extend(v.values())
            elif isinstance(v, list):
                stack.extend(v)
            elif isinstance(v, float):
                assert math.isfinite(v)


@FUZZ
@given(st.binary(max_size=400))
def test_read_mapping_and_load_scenario_random_bytes(raw):
    fd, path = tempfile.mkstemp(suffix='.yaml')
    try:
        with os.fdopen(fd, 'wb') as fh:
            fh.write(raw)
        only_input_errors(read_mapping, path)
        only_input_errors(load_scenario, path)
    finally:
        os.unlink(path)


# -- message validators -------------------------------------------------------------------
def float_list(max_size=40):
    return st.lists(floats, max_size=max_size)


point = st.builds(NS, x=floats, y=floats, z=floats)


@st.composite
def slot_msgs(draw, n=None, m=None):
    n = draw(st.one_of(st.just(n), uint32)) if n is not None else draw(uint32)
    m = draw(st.one_of(st.just(m), uint32)) if m is not None else draw(uint32)
    exact = draw(st.booleans()) and n * m <= 400 and n * n <= 400
    arr = (lambda size: st.lists(st.floats(-1, 1), min_size=size, max_size=size)) if exact else (lambda _s: float_list())
    return NS(slot=draw(uint32), num_antennas=n, num_users=m, w_real=draw(arr(n * m)), w_imag=draw(arr(n * m)),
              gd_real=draw(arr(n * n)), gd_imag=draw(arr(n * n)), user_rates=draw(float_list(10)),
              target_gains_w=draw(float_list(10)), weighted_sum_rate=draw(floats), power_w=draw(floats),
              uav_position=draw(point), status='optimal', message='')


@FUZZ
@given(slot_msgs(n=3, m=2), st.sampled_from([None, 3]), st.sampled_from([None, 2]), st.sampled_from([None, 5]))
def test_slot_beams(msg, n, m, p):
    out = only_input_errors(validation.slot_beams, msg, n, m, p, SMALL)
    if out is not None:
        w, gd = out
        assert w.shape == (msg.num_users, msg.num_antennas) and gd.shape == (msg.num_antennas,) * 2
        assert np.all(np.isfinite(w)) and np.all(np.isfinite(gd))
        assert p is None or msg.slot < p


@FUZZ
@given(st.lists(slot_msgs(n=2, m=1), max_size=5), st.integers(0, 5))
def test_beamforming_schedule(slots, p):
    out = only_input_errors(validation.beamforming_schedule, NS(slots=slots), 2, 1, p, SMALL)
    if out is not None:
        assert len(out) == p == len(slots) and [int(s.slot) for s in slots] == list(range(p))


@FUZZ
@given(st.integers(-2**31, 2**31 - 1), uint32, point)
def test_odometry_position(sec, nanosec, position):
    msg = NS(header=NS(stamp=NS(sec=sec, nanosec=nanosec)), pose=NS(pose=NS(position=position)))
    out = only_input_errors(validation.odometry_position, msg)
    if out is not None:
        assert all(math.isfinite(v) for v in out) and nanosec < 10**9


def scenario_msgs():
    return st.builds(NS, num_antennas=uint32, users=st.lists(point, max_size=20), targets=st.lists(point, max_size=20),
                     num_slots=uint32, horizon_s=floats)


@FUZZ
@given(scenario_msgs())
def test_scenario_sizes(msg):
    only_input_errors(validation.scenario_sizes, msg, SMALL)


@FUZZ
@given(st.lists(point, max_size=20), st.lists(slot_msgs(n=3, m=2), max_size=4), float_list(6), float_list(6))
def test_solve_request(positions, warm, starts, ends):
    req = NS(positions=positions, warm_start=warm, slot_start_s=starts, slot_end_s=ends)
    if not _refuses(validation.solve_request, req, 3, 2):   # accepted: the limits and lengths hold
        assert 0 < len(positions) <= SMALL.max_positions_per_request
        assert len(starts) in (0, len(positions)) and len(warm) in (0, len(positions))


@FUZZ
@given(st.lists(slot_msgs(n=3, m=2), max_size=4), st.integers(0, 4), st.text(max_size=10))
def test_solve_response(slots, n_positions, message):
    only_input_errors(validation.solve_response, NS(slots=slots, message=message), n_positions, 3, 2, 4, SMALL)


@FUZZ
@given(float_list(8), st.lists(point, max_size=8), st.lists(point, max_size=8), st.lists(point, max_size=3),
       st.lists(point, max_size=8))
def test_waypoints(t, pos, vel, acc, att):
    msg = NS(t=t, position=pos, velocity=vel, acceleration=acc, attitude=att)
    if not _refuses(validation.waypoints, msg):
        assert len(t) >= 2 and len(pos) == len(t) and all(b > a for a, b in zip(t, t[1:]))


def _refuses(fn, *args):
    try:
        fn(*args, SMALL)
    except InputError:
        return True
    return False


# model id -> (controls per slot, state size): what a node passes (the registered vehicle models'
# sizes, uav_dynamics_sim.vehicle_models.profile_sizes(); isac_common itself knows no model)
SIZES = {'3dof': (2, 4), '6dof': (3, 10)}


@FUZZ
@given(st.one_of(st.sampled_from(['3dof', '6dof', 'none']), st.text(max_size=6)), float_list(20), uint32,
       float_list(20), float_list(12), floats)
def test_control_profile(model, slot_times, nu, values, x0, step):
    msg = NS(model=model, slot_times=slot_times, num_controls=nu, values=values, initial_state=x0,
             integration_step_s=step)
    if not _refuses(lambda m, lim: validation.control_profile(m, lim, SIZES), msg):
        assert model in SIZES or model == validation.NO_MODEL
        if model in SIZES:
            assert nu == SIZES[model][0] and len(values) == nu * (len(slot_times) - 1) and len(x0) == SIZES[model][1]
        assert all(b > a for a, b in zip(slot_times, slot_times[1:]))
        assert all(math.isfinite(v) for v in values + x0)


def test_drop_log_admits_a_valid_message_and_drops_a_bad_one_with_one_log_line():
    lines = []
    drops = validation.DropLog(NS(warning=lines.append))
    good = NS(header=NS(stamp=NS(sec=1, nanosec=0)), pose=NS(pose=NS(position=NS(x=1.0, y=2.0, z=100.0))))
    bad = NS(header=good.header, pose=NS(pose=NS(position=NS(x=float('nan'), y=2.0, z=100.0))))
    assert drops.admit('/uav/odometry', validation.odometry_position, good) == (1.0, 2.0)
    for _ in range(3):
        assert drops.admit('/uav/odometry', validation.odometry_position, bad) is validation.DROPPED
    assert drops.counts == {'/uav/odometry': 3} and len(lines) == 1 and 'position' in lines[0]
    assert validation.DROPPED is not None        # a validator's None is a value, not a drop


# -- the params merge (`isac mission --params FILE` over config/mission.yaml) ---------------
def _mission_defaults() -> dict:
    from isac_bringup.paths import config_dir
    return read_mapping(config_dir() / 'mission.yaml')


MISSION_DEFAULTS = _mission_defaults()
NODES = sorted(MISSION_DEFAULTS)
PARAM_KEYS = sorted({k for v in MISSION_DEFAULTS.values() for k in v['ros__parameters']} | {'scenario', 'bogus'})
param_values = st.one_of(leaves, st.lists(st.one_of(floats, st.integers(), st.text(max_size=4)), max_size=4))


@st.composite
def params_files(draw):
    """A params file as parsed: mostly well-shaped (known nodes and keys, values of any type), at
    times a wrong shape at any level."""
    if draw(st.integers(0, 9)) == 0:
        return draw(structures)
    nodes = draw(st.lists(st.one_of(st.sampled_from(NODES), st.text(max_size=6)), max_size=4))
    out = {}
    for node in nodes:
        if draw(st.integers(0, 9)) == 0:
            out[node] = draw(structures)
        else:
            out[node] = {'ros__parameters': draw(st.dictionaries(st.sampled_from(PARAM_KEYS), param_values,
                                                                 max_size=6))}
    return out


@FUZZ
@given(params_files())
# found by the deep profile (346th example): an int literal beyond any float for a float parameter
# ended in an OverflowError traceback, not a one-line refusal
@example({'plant': {'ros__parameters': {'control_rate_hz': 10**400}}})
def test_params_merge(override):
    from isac_bringup.mission_params import MissionError, merge_params
    try:
        merged = merge_params(MISSION_DEFAULTS, override, 'fuzz.yaml')
    except MissionError as exc:
        assert str(exc) and '\n' not in str(exc) and 'fuzz.yaml' in str(exc)
        return
    # accepted: the defaults' nodes and keys exactly, each value of its default's type (a float
    # default takes an int as a float), the file's value where it gave one, the default elsewhere
    assert set(merged) == set(MISSION_DEFAULTS)
    for node, body in MISSION_DEFAULTS.items():
        given_ = override.get(node, {}).get('ros__parameters', {})
        for key, default in body['ros__parameters'].items():
            value = merged[node]['ros__parameters'][key]
            if key in given_:
                assert value == given_[key] and (not isinstance(default, float) or isinstance(value, float))
            else:
                assert value == default
            if isinstance(default, bool) or isinstance(value, bool):
                assert type(value) is type(default)
            elif isinstance(default, float):
                assert isinstance(value, float)
            elif not isinstance(default, list):
                assert type(value) is type(default), (node, key, value, default)
        assert set(merged[node]['ros__parameters']) == set(body['ros__parameters'])


def test_params_merge_refuses_an_integer_beyond_any_float_in_one_line():
    """Regression (the deep profile): `control_rate_hz: 1000...0` (401 digits) in a params file."""
    from isac_bringup.mission_params import MissionError, merge_params
    try:
        merge_params(MISSION_DEFAULTS, {'plant': {'ros__parameters': {'control_rate_hz': 10**400}}}, 'p.yaml')
    except MissionError as exc:
        assert str(exc) == ('params file p.yaml: plant.control_rate_hz must be a float, got an integer of 401 digits '
                            '(beyond the largest float)')
    else:
        raise AssertionError('an integer beyond any float was merged')
    # the largest float-sized integer is still a float parameter's value
    big = int(1e300)
    assert merge_params(MISSION_DEFAULTS, {'plant': {'ros__parameters': {'control_rate_hz': big}}},
                        'p.yaml')['plant']['ros__parameters']['control_rate_hz'] == 1e300
