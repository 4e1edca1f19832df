"""Docs that stay true (no ROS, no graph): every relative link and every backquoted repository path
in README.md, docs/*.md and the package READMEs names something that exists, the README stays a
five-minute read, and docs/METRICS.md lists every metrics field with the unit the code declares."""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'ros2_ws' / 'src'
PACKAGES = sorted(p.name for p in SRC.iterdir() if (p / 'package.xml').is_file())
DOCS = [ROOT / 'README.md', *sorted((ROOT / 'docs').glob('*.md')), *sorted(SRC.glob('*/README.md'))]
README_MAX_LINES = 250

LINK = re.compile(r'\[[^\]]*\]\(([^)\s]+)\)')
CODE_SPAN = re.compile(r'`([^`\n]+)`')
FENCE = re.compile(r'^```.*?^```', flags=re.M | re.S)
# a path token: no spaces, no placeholders or shell syntax, at least one '/' or a bare *.py / *.md
PATHLIKE = re.compile(r'^[\w.\-]+(/[\w.\-]+)*/?$')
GENERATED = ('ros2_ws/install', 'ros2_ws/build', 'ros2_ws/log', '.venv', 'out/')
# first components that name a place inside a package (config/mission.yaml, test/test_x.py)
PACKAGE_DIRS = {'config', 'test', 'msg', 'srv', 'resource'}


def heading_anchors(text: str) -> set[str]:
    """The anchors GitHub gives a document's headings: lower case, punctuation dropped, spaces as
    hyphens (``## `isac mission` `` -> ``isac-mission``)."""
    heads = re.findall(r'^#{1,6} +(.+?) *$', FENCE.sub('', text), flags=re.M)
    return {re.sub(r'[^\w\- ]', '', h.lower()).replace(' ', '-') for h in heads}


def _top_level() -> set[str]:
    return {p.name for p in ROOT.iterdir() if not p.name.startswith('.')}


def _files_named(name: str) -> bool:
    return any(p for d in ('ros2_ws/src', 'tests', 'bench', 'tools', 'examples', 'docs')
               for p in (ROOT / d).rglob(name))


def path_exists(token: str, top: set[str]) -> bool | None:
    """Whether a backquoted ``token`` that names a repository path exists; None when it names
    none (a topic, a unit, a run's output, a ROS type of another package, a command)."""
    if not PATHLIKE.match(token) or token.startswith(GENERATED):
        return None
    parts = token.rstrip('/').split('/')
    first = parts[0]
    if len(parts) == 1:
        # a bare module or document name (`controller.py`): somewhere in the tree
        return _files_named(token) if re.fullmatch(r'[\w\-]+\.(py|md|sh)', token) else None
    if first in top:
        if (ROOT / first).is_file():
            return None   # nothing lies under a file: `isac/scenario` is a (relative) topic name, not a path
        return (ROOT / token).exists()
    if first in PACKAGES:
        if len(parts) == 3 and parts[1] in ('msg', 'srv') and '.' not in parts[2]:
            return (SRC / first / parts[1] / f'{parts[2]}.{parts[1]}').is_file()   # isac_msgs/msg/Type
        # from ros2_ws/src (`isac_planner/README.md`) or inside the Python package (`isac_tools/cells.py`)
        return (SRC / token).exists() or (SRC / first / token).exists()
    if first in PACKAGE_DIRS:
        return any((SRC / pkg / token).exists() for pkg in PACKAGES)
    return None


def _code_spans(text: str) -> list[str]:
    return CODE_SPAN.findall(FENCE.sub('', text))


def _prose_paths(text: str, top: set[str]) -> list[str]:
    """Paths written without backquotes (``see docs/STUDIES.md``) that start at a top-level
    directory of the repository."""
    dirs = '|'.join(sorted(re.escape(d) for d in top if (ROOT / d).is_dir()))
    pat = re.compile(rf'(?<![\w/.`<-])(?:{dirs})/[\w./\-]*[\w/]')
    prose = CODE_SPAN.sub('', FENCE.sub('', text))
    return [m.rstrip('.') for m in pat.findall(LINK.sub('', prose))]


def test_readme_is_short() -> None:
    n = len((ROOT / 'README.md').read_text().splitlines())
    assert n <= README_MAX_LINES, f'README.md has {n} lines (at most {README_MAX_LINES}: move detail into docs/)'


@pytest.mark.parametrize('doc', DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_exists(doc: Path) -> None:
    missing = []
    for target in LINK.findall(doc.read_text()):
        if re.match(r'^[a-z][a-z0-9+.\-]*:', target):
            continue                                   # https:, mailto:
        if target.startswith('#'):
            target = doc.name + target                 # an anchor in the same file
        path, _, anchor = target.partition('#')
        dest = doc.parent / path
        if not dest.exists() or (anchor and dest.suffix == '.md' and anchor not in heading_anchors(dest.read_text())):
            missing.append(target)
    assert not missing, f'{doc.relative_to(ROOT)}: links to nothing: {missing}'


@pytest.mark.parametrize('doc', DOCS, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_backquoted_repository_path_exists(doc: Path) -> None:
    top = _top_level()
    text = doc.read_text()
    missing = [t for t in _code_spans(text) + _prose_paths(text, top) if path_exists(t, top) is False]
    assert not missing, f'{doc.relative_to(ROOT)}: names paths that do not exist: {missing}'


def test_the_path_check_can_fail() -> None:
    """The checker itself: a moved file, a package-relative module and a message type resolve the
    way the docs use them, and made-up ones are reported."""
    top = _top_level()
    assert path_exists('isac_tools/cells.py', top) is True
    assert path_exists('isac_msgs/msg/PlannerStatus', top) is True
    assert path_exists('docs/ARCHITECTURE.md', top) is True
    assert path_exists('uav_dynamics_sim/vehicle.py', top) is False        # moved to isac_common
    assert path_exists('isac_msgs/msg/NoSuchType', top) is False
    assert path_exists('tests/test_config.py', top) is False
    assert path_exists('no_such_module.py', top) is False
    assert path_exists('/isac/scenario', top) is None and path_exists('bits/s/Hz', top) is None
    assert path_exists('isac/scenario', top) is None and path_exists('tests/no_such/x.py', top) is False
    assert {'isac-mission', 'tools-in-tools', 'with-a-full-ros-2-install'} <= heading_anchors(
        '## `isac mission`\n## Tools in `tools/`\n## With a full ROS 2 install\n')


def test_metrics_doc_lists_every_field_with_its_unit() -> None:
    """docs/METRICS.md's table against the code's catalogue (``isac_analysis.metrics.FIELDS``)."""
    from isac_analysis.metrics import FIELDS
    rows = dict(re.findall(r'^\| `([^`]+)` \| ([^|]+?) \|', (ROOT / 'docs' / 'METRICS.md').read_text(), flags=re.M))
    assert {k: u for k, (u, _meaning) in FIELDS.items()} == rows
