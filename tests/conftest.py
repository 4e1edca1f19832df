"""Fixtures of the graph tests: an isolated ROS domain per test session, a test node,
and a graph of processes torn down (with exit-code checks) after each test."""
from __future__ import annotations

import os
import random
import socket
import sys
from pathlib import Path

import pytest

# tests/ (graph.py) and tests/helpers/ (test-local modules) importable from every test module
sys.path.insert(0, str(Path(__file__).resolve().parent / 'helpers'))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from graph import Graph, TestNode  # noqa: E402

_reservation: socket.socket | None = None


def _reserve_domain() -> int:
    """A ROS domain id for this session (1..101, in an order seeded by the pid), held for the
    whole session, so parallel test runs never cross-talk."""
    global _reservation
    from isac_bringup.domains import reserve_domain
    ids = list(range(1, 102))
    random.Random(os.getpid()).shuffle(ids)
    domain, _reservation = reserve_domain(ids)
    return domain


def pytest_configure(config: pytest.Config) -> None:
    if 'ROS_DOMAIN_ID' not in os.environ or os.environ.get('ISAC_TEST_DOMAIN') != 'fixed':
        os.environ['ROS_DOMAIN_ID'] = str(_reserve_domain())
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


def pytest_report_header(config: pytest.Config) -> str:
    return f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST"


@pytest.fixture(scope='session')
def test_node():
    node = TestNode()
    yield node
    node.close()


@pytest.fixture(scope='session')
def shared_plan_cache(tmp_path_factory) -> Path:
    """One `--plan-cache` directory for the whole run, shared by the xdist workers (the parent of
    their base temps): the missions that test a flight, not its planning, fly the same quick plan;
    the first to need it plans, the others read it back (isac_planner.plan_cache: the key is the
    scenario, both nodes' parameters and the planning code; entries are renamed into place, so two
    workers planning the same key at once both store a whole plan). Planning is tested apart:
    test_mission's cache test plans into its own cache, the planner and scheme tests plan in-process."""
    base = tmp_path_factory.getbasetemp()
    cache = (base.parent if os.environ.get('PYTEST_XDIST_WORKER') else base) / 'shared-plan-cache'
    cache.mkdir(exist_ok=True)
    return cache


@pytest.fixture
def graph(test_node, tmp_path):
    """Start processes with ``graph.start``/``graph.run_node``; at teardown every process
    is stopped and must have exited cleanly (post-shutdown check), unless the test
    recorded the codes it expects in ``graph.expected_exit``."""
    g = Graph(test_node, tmp_path)
    g.expected_exit = {}
    before = test_node.endpoints()
    yield g
    codes = g.shutdown()
    test_node.destroy_endpoints_since(before)
    bad = {name: code for name, code in codes.items()
           if code not in g.expected_exit.get(name, (0,))}
    if bad:
        details = '\n'.join(f'--- {n} (exit {c}) ---\n{g.procs[n].tail(25)}' for n, c in bad.items())
        pytest.fail(f'post-shutdown check: unexpected exit codes {bad}\n{details}')


# Modules that take longest (graph tests with whole missions or flights, end-to-end plans), in
# about that order: with parallel processes (`make test`: pytest-xdist, --dist loadfile) they
# start first, so that no long module begins last and runs alone. Every other module keeps its
# collection order after them. Only the order changes, never what runs.
_LONGEST_FIRST = (   # module totals of a `pytest --durations=0` run, longest first (2026-12-18)
    'tests/test_cells_tiny.py',         # two cheap missions behind two LocalClusters (make test-cluster)
    'tests/test_hostile.py',
    'tests/test_mission.py',
    'tests/test_namespaces.py',         # two missions at once, one of them served live (2026-12-22)
    'tests/test_live.py',
    'tests/test_mission_infeasible.py',
    'tests/test_replan.py',
    'tests/test_service_queue.py',
    'tests/test_flight_verdict.py',
    'ros2_ws/src/isac_beamformer/test/test_slot_solver.py',
    'tests/test_analyze.py',
    'ros2_ws/src/isac_planner/test/test_acceptance.py',
    'tests/test_cli_topic.py',
    'ros2_ws/src/isac_planner/test/test_plan.py',
    'ros2_ws/src/isac_planner/test/test_plan_p2.py',
    'tests/test_hostile_mission.py',
    'tests/test_beamformer_node.py',
    'tests/test_cli_bag.py',
    'ros2_ws/src/isac_beamformer/test/test_slot_integrated.py',
    'tests/test_plant.py',
    'tests/test_recorder.py',
    'tests/test_planner_node.py',
    'tests/test_outputs.py',
    'tests/test_cli_pub_record.py',
    'ros2_ws/src/isac_common/test/test_fuzz.py',
    'tests/test_cli_voice.py',
    'ros2_ws/src/isac_analysis/test/test_animation.py',
)


def pytest_collection_modifyitems(session: pytest.Session, config: pytest.Config, items: list) -> None:
    rank = {name: i for i, name in enumerate(_LONGEST_FIRST)}
    root = Path(str(config.rootpath))

    def key(item) -> int:
        try:
            rel = Path(str(item.path)).relative_to(root).as_posix()
        except ValueError:
            return len(rank)
        return rank.get(rel, len(rank))

    items.sort(key=key)   # stable: collection order within a module and among the rest
