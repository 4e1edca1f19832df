"""The flight verdict in the real graph (issue 27): a quick P0 mission flown into a constant wind
stronger than the rotors can hold ends "completed with violations", exit 3, with its bag closed
and readable (decoded here with mcap + mcap_ros2, independently of the project's reader) and
metrics.json naming each bound, measured vs allowed. The mission that meets its bounds (exit 0,
verdict held) is test_mission.py's quick mission."""
import json
import math

import numpy as np
import yaml

from mission_run import FAST, run_isac  # noqa: E402

# the shipped bounds (config/mission.yaml isac_mission), written here as the test's own numbers
TOLERANCE_M, BELOW_FRACTION, SATURATION_FRACTION = 1.0, 0.01, 0.05


def _decode(bag):
    """topic -> decoded messages, with mcap_ros2 from the definitions stored in the MCAP file."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    (path,) = list(bag.glob('*.mcap'))
    got: dict[str, list] = {}
    with open(path, 'rb') as f:
        for _schema, channel, _message, decoded in make_reader(
                f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            got.setdefault(channel.topic, []).append(decoded)
    return got


def test_a_flight_blown_off_its_route_completes_with_violations(tmp_path, shared_plan_cache):
    from isac_common.scenario import load_scenario
    scn = load_scenario('quick')
    veh = scn.vehicle_params()
    weight = veh.mass * veh.g
    # the largest horizontal force the rotors balance at full lift while carrying the weight
    hold_n = weight * math.sqrt(veh.max_thrust_to_weight ** 2 - 1.0)
    wind = [1.5 * hold_n, 0.0]
    params = {**FAST, 'plant': {'ros__parameters': {'wind_force_n': wind}}}
    pf = tmp_path / 'windy.yaml'
    pf.write_text(yaml.safe_dump(params))
    out = tmp_path / 'run'
    # P0: the cheapest plan that flies (the scheme does not matter to a wind no rotor can hold)
    r = run_isac('mission', '--scenario', 'quick', '--scheme', 'P0', '--params', str(pf), '--out', str(out),
                 '--domain', 'auto', '--no-figures', '--plan-cache', str(shared_plan_cache))   # a flight test
    assert r.returncode == 3, r.stdout[-3000:] + r.stderr[-3000:]
    said = [ln for ln in r.stdout.splitlines() if ln.startswith('[mission] ')]
    lines = [ln for ln in said if ln.startswith('[mission] completed with violations: ')]
    assert len(lines) == 1 and not any(ln.startswith('[mission] done') for ln in said), r.stdout[-3000:]
    assert not (out / 'FAILED').exists() and (out / 'metrics.json').is_file()

    # the bag: closed (metadata written) and readable by a reader of its own
    meta = yaml.safe_load((out / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] > 0
    got = _decode(out / 'bag')
    status = got['/uav/flight_status'][-1]
    assert status.state == 'complete'
    odom = got['/uav/odometry'][-1].pose.pose.position
    final_odom = math.hypot(odom.x - scn.goal[0], odom.y - scn.goal[1])
    assert final_odom > TOLERANCE_M          # the vehicle truly missed p_F
    # time with a target below threshold, from the recorded gains (sample count x control period)
    gains = got['/isac/sensing/beam_pattern_gain']
    below = [bool(np.any(np.asarray(g.gains_w) < np.asarray(g.thresholds_w))) for g in gains]
    below_s = sum(below) * scn.horizon_s / (len(gains) - 1)

    m = json.loads((out / 'metrics.json').read_text())
    v = m['verdict']
    assert set(v['bounds']) == {'final_position_error', 'time_below_threshold', 'rotor_saturation'}
    allowed = {'final_position_error': TOLERANCE_M, 'time_below_threshold': BELOW_FRACTION * scn.horizon_s,
               'rotor_saturation': SATURATION_FRACTION * scn.horizon_s}
    measured = {'final_position_error': status.final_position_error_m, 'time_below_threshold': below_s,
                'rotor_saturation': status.saturation_time_s}
    tol = {'final_position_error': 1e-9, 'time_below_threshold': 0.05, 'rotor_saturation': 1e-9}
    for name, b in v['bounds'].items():
        assert set(b) == {'measured', 'allowed', 'unit', 'held'}, b
        assert abs(b['allowed'] - allowed[name]) < 1e-9, (name, b)
        assert abs(b['measured'] - measured[name]) <= tol[name], (name, b, measured[name])
        assert b['held'] is (b['measured'] <= b['allowed']), (name, b)
        if not b['held']:   # the console line names each missed bound, measured vs allowed
            assert f"{name.replace('_', ' ')} {b['measured']:.3g} {b['unit']} vs allowed " in lines[0], lines[0]
    assert v['bounds']['final_position_error']['held'] is False and v['held'] is False
    assert v['status'] == 'completed with violations'
    print(f'wind {wind[0]:.1f} N (holdable {hold_n:.1f} N): {lines[0]}')
