"""The house rules of docs/ARCHITECTURE.md, checked on the source itself (no ROS graph):
no import cycle between or inside packages, every cross-package import declared in package.xml,
every package importable on its own, topic names and the sim-time offset written once, the
documented topic table equal to isac_common.topics, node parameter defaults equal to the one
mission config."""
from __future__ import annotations

import ast
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

from isac_common import topics

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'ros2_ws' / 'src'
PACKAGES = ('isac_common', 'uav_dynamics_sim', 'isac_beamformer', 'isac_planner', 'isac_world', 'isac_analysis',
            'isac_bringup', 'isac_live', 'isac_tools')


def _modules(pkg: str) -> dict[str, Path]:
    base = SRC / pkg / pkg
    out = {}
    for f in base.rglob('*.py'):
        rel = f.relative_to(SRC / pkg).with_suffix('')
        parts = list(rel.parts)
        if parts[-1] == '__init__':
            parts = parts[:-1]
        out['.'.join(parts)] = f
    return out


def _imports(path: Path, modname: str) -> set[str]:
    """Absolute names of the modules imported by one file (relative imports resolved)."""
    tree = ast.parse(path.read_text(), str(path))
    pkg_parts = modname.split('.') if path.name == '__init__.py' else modname.split('.')[:-1]
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg_parts[:len(pkg_parts) - node.level + 1]
                mod = '.'.join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ''
            found.add(mod)
            for a in node.names:      # `from pkg import module`
                found.add(f'{mod}.{a.name}')
    return found


def _declared_deps(pkg: str) -> set[str]:
    root = ET.parse(SRC / pkg / 'package.xml').getroot()
    return {e.text.strip() for tag in ('depend', 'exec_depend', 'build_depend') for e in root.iter(tag)}


def _module_graph() -> dict[str, set[str]]:
    mods = {}
    for pkg in PACKAGES:
        mods.update(_modules(pkg))
    graph = {}
    for name, path in mods.items():
        # a submodule importing its own package's __init__ (`from . import x`) is not a cycle
        graph[name] = {m for m in _imports(path, name)
                       if m in mods and m != name and not name.startswith(m + '.')}
    return graph


def _find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state:
                cyc = visit(m)
                if cyc:
                    return cyc
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            cyc = visit(n)
            if cyc:
                return cyc
    return None


def test_no_import_cycle_between_or_inside_packages() -> None:
    graph = _module_graph()
    assert _find_cycle(graph) is None, f'import cycle: {" -> ".join(_find_cycle(graph))}'
    pkg_graph = {p: {m.split('.')[0] for n in graph if n.split('.')[0] == p for m in graph[n]} - {p}
                 for p in PACKAGES}
    assert _find_cycle(pkg_graph) is None, pkg_graph
    assert pkg_graph['isac_common'] == set()


def test_no_package_imports_a_package_above_it() -> None:
    """PACKAGES is the stack, bottom to top: a package imports (AST, lazy imports included) only
    packages below it. In particular isac_analysis (what a recorded mission says) imports neither
    isac_bringup nor isac_tools, and isac_bringup (what brings a mission up) never isac_tools."""
    upward = []
    for i, pkg in enumerate(PACKAGES):
        above = set(PACKAGES[i + 1:])
        for name, path in _modules(pkg).items():
            for m in sorted({m.split('.')[0] for m in _imports(path, name)} & above):
                upward.append(f'{path.relative_to(SRC).as_posix()} imports {m}')
    assert not upward, 'imports up the stack: ' + '; '.join(upward)
    assert PACKAGES.index('isac_analysis') < PACKAGES.index('isac_bringup') < PACKAGES.index('isac_tools')


def test_cross_package_imports_are_declared() -> None:
    for pkg in PACKAGES:
        used = set()
        for name, path in _modules(pkg).items():
            used |= {m.split('.')[0] for m in _imports(path, name)}
        ours = (used & (set(PACKAGES) | {'isac_msgs'})) - {pkg}
        ros = {m for m in used if m.endswith('_msgs') or m.endswith('_interfaces') or m in
               ('rclpy', 'ament_index_python', 'std_srvs')} - {pkg}
        missing = (ours | ros) - _declared_deps(pkg)
        assert not missing, f'{pkg} imports {sorted(missing)} without declaring them in package.xml'


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_imports_in_isolation(pkg: str) -> None:
    """Each package imports in a fresh interpreter, and importing it drags in no package it
    does not declare."""
    code = ('import sys, importlib; importlib.import_module(%r); '
            'print(" ".join(sorted({m.split(".")[0] for m in sys.modules})))' % pkg)
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    loaded = set(out.stdout.split()) & set(PACKAGES)
    assert loaded - {pkg} <= _declared_deps(pkg)


_TOPIC_NAME = re.compile(r'/?(?:isac|uav)/[a-z_/]+|/clock|/?isac_beamformer/solve')


def _docstrings(tree: ast.AST) -> set[int]:
    ids = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = getattr(node, 'body', [])
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                ids.add(id(body[0].value))
    return ids


def test_topic_names_written_once() -> None:
    """No string in the package code is a topic or service name, except in isac_common/topics.py
    (examples inside help texts and docstrings are prose, not names the code uses)."""
    offenders = []
    for pkg in PACKAGES:
        for path in (SRC / pkg / pkg).rglob('*.py'):
            if path.name == 'topics.py' and pkg == 'isac_common':
                continue
            tree = ast.parse(path.read_text())
            docs = _docstrings(tree)
            for node in ast.walk(tree):
                if (isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs
                        and _TOPIC_NAME.fullmatch(node.value)):
                    offenders.append(f'{path.relative_to(ROOT)}:{node.lineno}: {node.value}')
    assert not offenders, 'topic names outside isac_common/topics.py:\n' + '\n'.join(offenders)


def test_sim_time_offset_written_once() -> None:
    pat = re.compile(r'nanosec\s*-\s*1\.0|-\s*1\.0\s*\)\s*\*\s*1e9|\+\s*1\.0\)\s*\*\s*1e9')
    offenders = [f'{p.relative_to(ROOT)}:{i}' for pkg in PACKAGES for p in (SRC / pkg / pkg).rglob('*.py')
                 for i, line in enumerate(p.read_text().splitlines(), 1) if pat.search(line)]
    assert not offenders, offenders


def test_dbm_conversion_written_once() -> None:
    pat = re.compile(r'1e-3\s*\*\s*10(\.0)?\s*\*\*|10(\.0)?\s*\*\*\s*\([^)]*/\s*10(\.0)?\)\s*\*\s*1e-3|\*\s*1e3\)')
    offenders = [f'{p.relative_to(ROOT)}:{i}' for pkg in PACKAGES for p in (SRC / pkg / pkg).rglob('*.py')
                 if not (pkg == 'isac_common' and p.name == 'units.py')
                 for i, line in enumerate(p.read_text().splitlines(), 1) if pat.search(line)]
    assert not offenders, offenders


def test_documented_topic_table_matches_contract() -> None:
    doc = (ROOT / 'docs' / 'ARCHITECTURE.md').read_text()
    rows = re.findall(r'^\| `((?:clock|isac/|uav/)[^`]*)` \| ([\w/]+) \| (\w+) \|$', doc, flags=re.M)
    assert {(t.name, t.msgtype, t.kind) for t in topics.MISSION_TOPICS} == set(rows)


# node name in the mission config -> the module that declares its parameters
NODE_MODULES = {
    'planner': SRC / 'isac_planner' / 'isac_planner' / 'planner_node.py',
    'isac_beamformer': SRC / 'isac_beamformer' / 'isac_beamformer' / 'beamformer_node.py',
    'plant': SRC / 'uav_dynamics_sim' / 'uav_dynamics_sim' / 'plant_node.py',
    'sensing_monitor': SRC / 'isac_beamformer' / 'isac_beamformer' / 'sensing_monitor_node.py',
    'recorder': SRC / 'isac_bringup' / 'isac_bringup' / 'recorder_node.py',
    'visualizer': SRC / 'isac_bringup' / 'isac_bringup' / 'visualizer_node.py',
    'live': SRC / 'isac_live' / 'isac_live' / 'live_node.py',
    'isac_world': SRC / 'isac_world' / 'isac_world' / 'world_node.py',
}


def _declared_defaults(path: Path) -> dict:
    """Literal defaults of ``declare_parameter('name', default, ...)`` calls in one module (also
    through an alias ``d = self.declare_parameter``)."""
    tree = ast.parse(path.read_text())
    names = {'declare_parameter'} | {
        t.id for node in ast.walk(tree) if isinstance(node, ast.Assign)
        and isinstance(node.value, ast.Attribute) and node.value.attr == 'declare_parameter'
        for t in node.targets if isinstance(t, ast.Name)}
    out = {}
    for node in ast.walk(tree):
        if (isinstance(node, ast.Call) and getattr(node.func, 'attr', getattr(node.func, 'id', None))
                in names and len(node.args) >= 2 and isinstance(node.args[0], ast.Constant)):
            try:
                out[node.args[0].value] = ast.literal_eval(node.args[1])
            except ValueError:
                pass            # a computed default: not comparable statically
    return out


# node name in the mission config -> the plain module holding its parameter table (isac_common.params:
# ``parameters()``, declared by the node with isac_common.node_runtime.declare)
NODE_TABLES = {
    'planner': 'isac_planner.planner_params',
    'isac_beamformer': 'isac_beamformer.beamformer_params',
    'plant': 'uav_dynamics_sim.plant_params',
    'recorder': 'isac_bringup.recorder_params',
}


def _table_defaults(node: str) -> dict:
    """Defaults a node declares from its parameter table (not literals in its module)."""
    if node not in NODE_TABLES:
        return {}
    from importlib import import_module
    from isac_common.params import defaults
    return defaults(import_module(NODE_TABLES[node]).parameters())


def test_node_defaults_equal_the_mission_config() -> None:
    config = yaml.safe_load((SRC / 'isac_bringup' / 'config' / 'mission.yaml').read_text())
    diffs = []
    for node, body in config.items():
        if node not in NODE_MODULES or not NODE_MODULES[node].exists():
            continue
        declared = {**_declared_defaults(NODE_MODULES[node]), **_table_defaults(node)}
        for key, value in body['ros__parameters'].items():
            if key in declared and declared[key] != value:
                diffs.append(f'{node}.{key}: node declares {declared[key]!r}, mission.yaml has {value!r}')
    assert not diffs, '\n'.join(diffs)


def test_scheme_names_written_only_in_their_spec_modules() -> None:
    """No product module branches on or lists a scheme by name: a string literal equal to an
    installed scheme's name appears only in that scheme's module (its spec) and, for the one
    default, in isac_planner/schemes/__init__.py (DEFAULT_SCHEME; mission.yaml equals it)."""
    from isac_planner import schemes
    names = set(schemes.names())
    homes = {Path(sys.modules[schemes.get(n).build.__module__].__file__).resolve(): n for n in names}
    default_home = Path(schemes.__file__).resolve()
    found = []
    for pkg in PACKAGES:
        for f in (SRC / pkg / pkg).rglob('*.py'):
            for node in ast.walk(ast.parse(f.read_text(), str(f))):
                if not (isinstance(node, ast.Constant) and node.value in names):
                    continue
                ok = homes.get(f.resolve()) == node.value or (f.resolve() == default_home
                                                               and node.value == schemes.DEFAULT_SCHEME)
                if not ok:
                    found.append(f'{f.relative_to(ROOT)}:{node.lineno}: {node.value!r}')
    assert not found, 'scheme names outside their spec modules:\n' + '\n'.join(found)


MAX_MODULE_LINES = 600   # issue 24: a longer module is split along its jobs


def test_no_product_module_above_600_lines() -> None:
    """No Python module of the product (ros2_ws/src, the packages' test/ folders aside) is longer
    than MAX_MODULE_LINES lines."""
    seen = [f for f in sorted(SRC.rglob('*.py')) if 'test' not in f.relative_to(SRC).parts]
    assert {f.relative_to(SRC).parts[0] for f in seen} >= set(PACKAGES)   # the scan reads the product
    sizes = {f.relative_to(ROOT): len(f.read_text().splitlines()) for f in seen}
    too_long = [f'{path}: {n} lines' for path, n in sorted(sizes.items()) if n > MAX_MODULE_LINES]
    assert not too_long, (f'modules above {MAX_MODULE_LINES} lines (split them along their jobs):\n'
                          + '\n'.join(too_long))


NODE_MAX_LINES = 150     # issue 24: a node is thin wiring (ros2/examples' rclpy nodes: ~50 lines)


def test_nodes_are_thin() -> None:
    """Every ``*_node.py`` in ros2_ws/src has at most NODE_MAX_LINES lines: what a node decides lives
    in plain modules (docs/ARCHITECTURE.md, "The nodes and the plain modules behind them")."""
    nodes = sorted(SRC.rglob('*_node.py'))
    assert len(nodes) >= len(NODE_MODULES)      # the glob sees the nodes (a moved tree would pass vacuously)
    long = [f'{p.relative_to(ROOT)}: {n} lines' for p in nodes
            if (n := len(p.read_text().splitlines())) > NODE_MAX_LINES]
    assert not long, f'nodes over {NODE_MAX_LINES} lines:\n' + '\n'.join(long)


def test_nodes_declare_their_parameter_tables() -> None:
    """A node with a parameter table declares exactly that table (so the defaults compared with the
    mission config above are the node's)."""
    for node, module in NODE_TABLES.items():
        tree = ast.parse(NODE_MODULES[node].read_text())
        imported = {(module if n.level and module.endswith(f'.{n.module}') else n.module, a.name)
                    for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) for a in n.names}
        assert (module, 'parameters') in imported, f'{node} does not import {module}.parameters'
        calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, 'id', '') == 'declare']
        assert any(isinstance(c.args[1], ast.Call) and getattr(c.args[1].func, 'id', '') == 'parameters'
                   for c in calls if len(c.args) == 2), f'{node} does not declare(self, parameters())'


# modules that may import rclpy besides the nodes: the shared node runtime and QoS profiles, the
# recorder's process runtime, the mission launcher's graph watcher and the ros2cli verbs (clients of a graph)
RCLPY_ALLOWED = {'isac_common/node_runtime.py', 'isac_common/qos.py', 'isac_bringup/recorder_runtime.py',
                 'isac_bringup/mission_processes.py'}


def test_rclpy_only_in_nodes_and_runtimes() -> None:
    """The plain modules behind the nodes import no rclpy (docs/ARCHITECTURE.md): only ``*_node.py``,
    RCLPY_ALLOWED and ``isac_tools/ros2cli``."""
    offenders = []
    for pkg in PACKAGES:
        for name, path in _modules(pkg).items():
            rel = path.relative_to(SRC / pkg).as_posix()
            if path.name.endswith('_node.py') or rel in RCLPY_ALLOWED or rel.startswith('isac_tools/ros2cli/'):
                continue
            if any(m == 'rclpy' or m.startswith('rclpy.') for m in _imports(path, name)):
                offenders.append(rel)
    assert not offenders, 'rclpy imported outside the nodes: ' + ', '.join(sorted(offenders))


def test_vehicle_model_ids_written_only_in_their_homes() -> None:
    """No product module compares a vehicle model id by name (everything that differs between models
    reads its spec, uav_dynamics_sim.vehicle_models): a string literal equal to an installed model's
    id appears only in the module of its model class (its ``name``), in isac_common/vehicle.py (the
    plant's own model, PLANT_MODEL) and, for the model a scheme flies, in that scheme's spec module."""
    from isac_planner import schemes
    from uav_dynamics_sim import vehicle_models
    ids = set(vehicle_models.ids())
    assert {'3dof', '6dof'} <= ids
    homes: dict[Path, set[str]] = {}
    for i in ids:
        homes.setdefault(Path(sys.modules[type(vehicle_models.make_model(i)).__module__].__file__).resolve(), set()).add(i)
    from isac_common.vehicle import PLANT_MODEL
    homes.setdefault((SRC / 'isac_common' / 'isac_common' / 'vehicle.py').resolve(), set()).add(PLANT_MODEL)
    for n in schemes.names():
        spec = schemes.get(n)
        if spec.model is not None:
            homes.setdefault(Path(sys.modules[spec.build.__module__].__file__).resolve(), set()).add(spec.model)
    found = []
    for pkg in PACKAGES:
        for f in (SRC / pkg / pkg).rglob('*.py'):
            for node in ast.walk(ast.parse(f.read_text(), str(f))):
                if isinstance(node, ast.Constant) and node.value in ids and node.value not in homes.get(f.resolve(), ()):
                    found.append(f'{f.relative_to(ROOT)}:{node.lineno}: {node.value!r}')
    assert not found, 'vehicle model ids outside their homes:\n' + '\n'.join(found)
