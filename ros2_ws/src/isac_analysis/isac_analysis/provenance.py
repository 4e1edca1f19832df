"""Where a bag comes from: the provenance record every recorded bag carries, and its reading.

The record is a string map (MCAP metadata record ``isac.provenance``; in every storage also the
JSON value of ``custom_data['isac.provenance']`` in metadata.yaml: :mod:`isac_analysis.bag_io`).
Keys (all values strings):

    flown_commit, flown_dirty   the source commit of the code that flew and whether tracked files
                                differed from it ('true' / 'false' / 'unknown')
    flown_diff_sha256           SHA-256 of those uncommitted changes (``git diff HEAD``; 'unknown')
    command_line                the command that started the recording (``isac mission ...``)
    version.<dist>              Python distributions of the run (rclpy wheel, numerics, rosbags, ...)
    ros_distro                  the ROS 2 distribution of the wheels and message definitions
    scenario, scenario_sha256   scenario name and SHA-256 of the scenario.yaml flown (attached)
    params_sha256               SHA-256 of the params.yaml of every node (attached)
    seed                        the mission seed (plant disturbances and world: isac_common.seeds)
    world_profile               the world profile the users move in (isac_world.world; 'static': the
                                paper's, nothing moves; isac_common/config/worlds.yaml)
    disturbance_profile         the plant disturbance profile: a name (config/disturbances.yaml),
                                'file <path>', or 'params' (the plant values of params.yaml)
    recorded_at_utc             ISO 8601 start of the recording
    namespace                   the recorder's ROS namespace, the graph's ('/' by default): the bag's
                                topics are the table's names qualified in it (isac_common.topics);
                                set by the recorder itself; a bag without it was recorded at '/'

``isac mission`` writes the request file the recorder reads (recorder parameter ``provenance``:
the record plus the files to attach); a recorder started without one records a record of its
own (commit, dirty flag, command line, versions). No rclpy import.
"""
from __future__ import annotations

import datetime
import hashlib
import os
import subprocess
import sys
from pathlib import Path
from typing import Any, Mapping, Optional

import yaml

RECORD = 'isac.provenance'
NAMESPACE = 'namespace'   # record key: the graph's namespace (the recorder's own)
REPO_ROOT = Path(__file__).resolve().parents[4]   # the source tree (symlink install)
WORLD_PROFILE = 'static'      # a record without a world of its own: users and targets do not move (the paper's)
# the distributions whose versions a run depends on (requirements.txt pins them)
DISTRIBUTIONS = ('ros-rclpy', 'rosbags', 'numpy', 'scipy', 'cvxpy', 'clarabel', 'numba', 'matplotlib',
                 'foxglove-sdk', 'isac_bringup', 'isac_analysis', 'isac_tools', 'isac_live', 'isac_world',
                 'isac_planner', 'isac_beamformer', 'uav_dynamics_sim', 'isac_common', 'isac_msgs')
_MEDIA_TYPES = {'.yaml': 'application/yaml', '.yml': 'application/yaml', '.json': 'application/json'}


def _flag(value: Optional[bool]) -> str:
    return 'unknown' if value is None else str(bool(value)).lower()


def source_commit() -> str:
    """The commit this source tree is at: ``ISAC_SOURCE_COMMIT`` if set (a tree without .git,
    e.g. a container image built from a commit), else ``git rev-parse HEAD``; 'unknown' if
    neither is available."""
    env = os.environ.get('ISAC_SOURCE_COMMIT')
    if env:
        return env
    try:
        r = subprocess.run(['git', '-C', str(REPO_ROOT), 'rev-parse', 'HEAD'], capture_output=True, text=True,
                           timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return 'unknown'
    return r.stdout.strip() if r.returncode == 0 and r.stdout.strip() else 'unknown'


def tree_dirty() -> Optional[bool]:
    """Whether tracked files differ from the commit (None: not a git tree). Not part of the
    cell key: uncommitted edits are the user's responsibility, and the client warns."""
    if os.environ.get('ISAC_SOURCE_COMMIT'):
        return None
    try:
        r = subprocess.run(['git', '-C', str(REPO_ROOT), 'status', '--porcelain', '--untracked-files=no'],
                           capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return bool(r.stdout.strip()) if r.returncode == 0 else None


def tree_diff_sha256() -> Optional[str]:
    """SHA-256 of the uncommitted changes to tracked files (``git diff HEAD --binary``): two dirty
    trees at one commit run the same code iff these agree (None: not a git tree)."""
    if os.environ.get('ISAC_SOURCE_COMMIT'):
        return None
    try:
        r = subprocess.run(['git', '-C', str(REPO_ROOT), 'diff', 'HEAD', '--binary'], capture_output=True,
                           timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return None
    return hashlib.sha256(r.stdout).hexdigest() if r.returncode == 0 else None


def code_state() -> tuple[str, Optional[bool], Optional[str]]:
    """(commit, dirty, digest of the uncommitted changes) of this source tree."""
    return source_commit(), tree_dirty(), tree_diff_sha256()


def versions() -> dict[str, str]:
    """``version.<dist>`` of every distribution of :data:`DISTRIBUTIONS` (and Python)."""
    from importlib.metadata import PackageNotFoundError, version
    out = {'version.python': sys.version.split()[0]}
    for dist in DISTRIBUTIONS:
        try:
            out[f'version.{dist}'] = version(dist)
        except PackageNotFoundError:
            out[f'version.{dist}'] = 'not installed'
    return out


def bag_namespace(bag: Path) -> str:
    """The namespace a bag's topics were recorded in (its record's ``namespace``; '/' for a bag
    without one); ValueError with one line for a record naming no valid namespace."""
    from isac_common.topics import ROOT, normalize_namespace

    from .bag_io import bag_metadata
    record = bag_metadata(Path(bag), RECORD) or {}
    try:
        return normalize_namespace(record.get(NAMESPACE, ROOT))
    except ValueError as exc:
        raise ValueError(f'bag {bag}: provenance {NAMESPACE}: {exc}') from None


def sha256_file(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def base_record(command_line: str) -> dict[str, str]:
    """What any recording knows: code state, command line, versions, start time."""
    from .bag_io import ROS_DISTRO
    commit, dirty, diff = code_state()
    now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')
    return {'flown_commit': commit, 'flown_dirty': _flag(dirty), 'flown_diff_sha256': diff or 'unknown',
            'command_line': command_line,
            'ros_distro': ROS_DISTRO, 'recorded_at_utc': now, **versions()}


def mission_record(command_line: str, scenario_name: str, scenario_file: Path, params_file: Path,
                   seed: int, disturbance: Optional[str], world: str = WORLD_PROFILE) -> dict[str, str]:
    """The record of one ``isac mission`` run (its inputs as written into OUT)."""
    if not disturbance:
        profile = 'params'
    elif Path(disturbance).suffix in ('.yaml', '.yml') or Path(disturbance).is_file():
        profile = f'file {Path(disturbance).resolve()}'
    else:
        profile = disturbance
    return {**base_record(command_line), 'scenario': scenario_name, 'scenario_sha256': sha256_file(scenario_file),
            'params_sha256': sha256_file(params_file), 'seed': str(int(seed)), 'world_profile': str(world),
            'disturbance_profile': profile}


def write_request(path: Path, record: Mapping[str, str], attach: list[Path]) -> None:
    """The recorder's ``provenance`` file: the record and the files to attach to the bag."""
    Path(path).write_text(yaml.safe_dump({'record': dict(record), 'attach': [str(Path(p).resolve()) for p in attach]},
                                         sort_keys=False))


def media_type(name: str) -> str:
    return _MEDIA_TYPES.get(Path(name).suffix, 'application/octet-stream')


def read_request(path: Path) -> tuple[dict[str, str], list[tuple[str, bytes, str]]]:
    """(record, [(name, data, media type)]) of a request file; ValueError with one line if bad."""
    try:
        body = yaml.safe_load(Path(path).read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f'provenance file {path}: {exc}') from None
    if not isinstance(body, dict) or not isinstance(body.get('record'), dict) or \
            not isinstance(body.get('attach', []), list):
        raise ValueError(f'provenance file {path}: expected `record: {{...}}` and `attach: [paths]`')
    files = []
    for p in body.get('attach', []):
        try:
            files.append((Path(p).name, Path(p).read_bytes(), media_type(p)))
        except (OSError, TypeError) as exc:
            raise ValueError(f'provenance file {path}: cannot attach {p!r}: {exc}') from None
    return {str(k): str(v) for k, v in body['record'].items()}, files


def compare(record: Optional[Mapping[str, str]], analysed_commit: str, analysed_dirty: Optional[bool],
            analysed_diff: Optional[str]) -> tuple[dict[str, Any], Optional[str]]:
    """The commits of metrics.json's provenance and a warning when the analysing code is not the
    code that flew: another commit, or other uncommitted changes at the same commit (None: the
    same code, or unknown)."""
    rec = record or {}
    flown = rec.get('flown_commit')
    flown_dirty = {'true': True, 'false': False}.get(rec.get('flown_dirty', ''))
    out: dict[str, Any] = {'flown_commit': flown, 'flown_dirty': flown_dirty,
                           'analysed_commit': analysed_commit, 'analysed_dirty': analysed_dirty,
                           'analysed_diff_sha256': analysed_diff}
    if flown is None or 'unknown' in (flown, analysed_commit):
        out['code_differs'] = None
        return out, None
    if flown != analysed_commit:
        out['code_differs'] = True
        return out, (f'the analysing code differs from the code that flew: the bag was flown at commit '
                     f'{flown[:12]} and is analysed at {analysed_commit[:12]}')
    if not flown_dirty and not analysed_dirty:
        out['code_differs'] = False
        return out, None
    flown_diff = rec.get('flown_diff_sha256')
    if flown_diff in (None, 'unknown') or analysed_diff is None:
        out['code_differs'] = None      # dirty, and no digest to tell whether the changes agree
        return out, (f'commit {flown[:12]} with uncommitted changes: whether the analysing code is the code '
                     'that flew is unknown')
    out['code_differs'] = flown_diff != analysed_diff
    if not out['code_differs']:
        return out, None
    return out, (f'the analysing code differs from the code that flew: commit {flown[:12]} with other '
                 'uncommitted changes (git diff HEAD digests differ)')


def bag_provenance(request_file: str, namespace: str, command_line: str) -> tuple[dict[str, dict[str, str]], list]:
    """The metadata record and attachments (isac_analysis.bag_io.Attachment) of a recorded bag: the
    request file's (``isac mission``), else a record of the recorder's own (``command_line``); the
    record names the recorder's ``namespace``, in which the bag's topic names are qualified (analysis
    reads it)."""
    from .bag_io import Attachment
    if request_file:
        record, files = read_request(Path(request_file))
    else:
        record, files = base_record(command_line), []
    record[NAMESPACE] = namespace
    return {RECORD: record}, [Attachment(name, data, media) for name, data, media in files]
