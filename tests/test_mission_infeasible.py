"""`isac mission` with a plan that fails the planner's acceptance test: not flown (exit 1, the
reason in one line, FAILED, the bag readable), or flown on request (--fly-infeasible) and marked."""
import json
from pathlib import Path

import yaml

from mission_run import fast_params, last_message, run_isac  # noqa: E402

FLIGHT_VIOLATIONS = 3   # isac mission's exit code when the flight misses a bound (docs/CLI.md)


def unreachable_goal_scenario(tmp_path):
    """The quick scenario cut to 3 s (3 slots): p_F is 100 m away and the 3-DoF start flies
    away from it at 30 m/s, so the terminal condition (38e) cannot be met by any plan."""
    from isac_common.scenario import load_scenario
    p = tmp_path / 'short.yaml'
    p.write_text(yaml.safe_dump(load_scenario('quick').replace(horizon_s=3.0, num_slots=3).to_dict()))
    return str(p)


def test_infeasible_plan_fails_the_mission_with_its_reason(tmp_path):
    """A plan that fails the planner's acceptance test is not flown: exit 1, one line saying which
    constraint and by how much, FAILED, the bag closed and readable (the plan is in it)."""
    out = tmp_path / 'infeasible'
    r = run_isac('mission', '--scenario', unreachable_goal_scenario(tmp_path), '--scheme', 'P1',
                 '--params', fast_params(tmp_path), '--out', str(out))
    assert r.returncode == 1, r.stdout[-3000:] + r.stderr[-3000:]
    assert 'Traceback' not in r.stderr
    errors = [l for l in r.stderr.splitlines() if l.startswith('isac mission: error:')]
    assert len(errors) == 1 and 'plan published but infeasible' in errors[0], r.stderr
    assert 'terminal' in errors[0] and 'm from p_F' in errors[0], errors[0]
    failed = (out / 'FAILED').read_text()
    assert 'terminal' in failed and len(failed.strip().splitlines()) == 1
    assert not (out / 'metrics.json').exists() and 'flight complete' not in r.stdout
    from rosbags.highlevel import AnyReader
    with AnyReader([out / 'bag']) as reader:      # closed: the metadata is written, every message decodes
        status = [reader.deserialize(raw, c.msgtype) for c, _t, raw in
                  reader.messages(connections=[c for c in reader.connections if c.topic == '/isac/planner/status'])]
        assert status and status[-1].phase == 'failed' and 'terminal' in status[-1].message
        assert last_message(reader, '/isac/plan/waypoints') is not None       # published for inspection


def test_fly_infeasible_flies_and_marks_the_plan(tmp_path):
    """--fly-infeasible flies the same plan to the end and metrics.json says it was infeasible; the
    flight misses p_F by ~97 m, so the flight verdict ends it 'completed with violations' (exit 3),
    never done and never FAILED."""
    out = tmp_path / 'flown'
    r = run_isac('mission', '--scenario', unreachable_goal_scenario(tmp_path), '--scheme', 'P1',
                 '--params', fast_params(tmp_path), '--out', str(out), '--fly-infeasible', '--no-figures')
    assert r.returncode == FLIGHT_VIOLATIONS, r.stdout[-3000:] + r.stderr[-3000:]
    assert '--fly-infeasible' in r.stdout and 'flight complete' in r.stdout
    assert 'completed with violations: final position error' in r.stdout
    assert not (out / 'FAILED').exists()
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['plan_feasible'] is False
    assert metrics['provenance']['planner']['phase'] == 'failed'
    assert 'terminal' in metrics['provenance']['planner']['message']
    assert any('acceptance test' in w for w in metrics['warnings'])
    assert metrics['flight_state'] == 'complete'
    # the flight really is the infeasible plan's: it ends far from p_F
    assert metrics['final_position_error_m'] > 10.0


def test_a_second_graph_in_the_domain_fails_the_mission_with_its_names(tmp_path, test_node):
    """A node named like one of the mission's (another mission's plant) already in the ROS domain:
    the mission refuses to run beside it (exit 1, one line naming the node and --domain auto),
    FAILED, and it never starts its planner."""
    import rclpy
    other = rclpy.create_node('plant', context=test_node.context)
    try:
        out = tmp_path / 'clash'
        r = run_isac('mission', '--scenario', 'quick', '--scheme', 'P0', '--params', fast_params(tmp_path),
                     '--out', str(out), timeout=300)
    finally:
        other.destroy_node()
    assert r.returncode == 1, r.stdout[-3000:] + r.stderr[-3000:]
    errors = [l for l in r.stderr.splitlines() if l.startswith('isac mission: error:')]
    assert len(errors) == 1 and 'another ISAC graph' in errors[0] and 'plant' in errors[0], r.stderr
    assert '--domain auto' in errors[0] and 'Traceback' not in r.stderr
    assert 'another ISAC graph' in (out / 'FAILED').read_text()
    assert not (out / 'logs' / 'planner.log').exists()

