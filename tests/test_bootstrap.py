"""The bootstrap's failure modes: each gives one clear line and a non-zero exit."""
import os
import shutil
import subprocess

from graph import ROOT

BOOTSTRAP = str(ROOT / 'tools' / 'bootstrap.sh')


def run(env_extra, path=None):
    env = {k: v for k, v in os.environ.items() if not k.startswith('ISAC_')}
    env.update(env_extra)
    if path is not None:
        env['PATH'] = path
    r = subprocess.run(['bash', BOOTSTRAP], capture_output=True, text=True, env=env, timeout=300)
    lines = [l for l in r.stderr.splitlines() if l.strip() and not l.startswith('[setup]')]
    return r.returncode, lines


def fake_python(tmp_path, version):
    p = tmp_path / 'python3.11'
    p.write_text(f'#!/bin/sh\necho "{version}"\n')
    p.chmod(0o755)
    return str(p)


def test_wrong_python_version(tmp_path):
    code, lines = run({'ISAC_PYTHON': fake_python(tmp_path, '3.9'), 'ISAC_VENV': str(tmp_path / 'v')})
    assert code != 0 and len(lines) == 1
    assert 'Python 3.9' in lines[0] and 'need CPython 3.11' in lines[0]


def test_missing_compiler(tmp_path):
    bin_dir = tmp_path / 'bin'
    bin_dir.mkdir()
    for tool in ('bash', 'sha256sum', 'cut', 'cat', 'mkdir', 'flock', 'dirname', 'sort', 'find', 'grep',
                 'xargs', 'sed', 'rm', 'touch', 'make', 'g++', 'env'):
        found = shutil.which(tool)
        if found:
            (bin_dir / tool).symlink_to(found)
    py = shutil.which('python3.11') or shutil.which('python3')
    (bin_dir / 'python3.11').symlink_to(py)
    code, lines = run({'ISAC_VENV': str(tmp_path / 'v')}, path=str(bin_dir))
    assert code != 0 and len(lines) == 1
    assert "'gcc' not found" in lines[0] and 'build-essential' in lines[0]


def test_unreachable_registry(tmp_path):
    code, lines = run({'ISAC_VENV': str(tmp_path / 'v'), 'PIP_INDEX_URL': 'http://127.0.0.1:9/simple',
                       'PIP_FIND_LINKS': '', 'PIP_NO_INDEX': '', 'PIP_RETRIES': '0', 'PIP_TIMEOUT': '2',
                       'PIP_CONFIG_FILE': os.devnull})
    assert code != 0 and len(lines) == 1
    assert 'could not download' in lines[0] and 'pip-install.log' in lines[0]


def test_failed_colcon_build(tmp_path):
    ws = tmp_path / 'ws'
    pkg = ws / 'src' / 'broken_pkg'
    (pkg / 'resource').mkdir(parents=True)
    (pkg / 'resource' / 'broken_pkg').touch()
    (pkg / 'package.xml').write_text(
        (ROOT / 'ros2_ws/src/isac_planner/package.xml').read_text().replace('isac_planner', 'broken_pkg'))
    (pkg / 'setup.py').write_text("from setuptools import setup\nsetup(name='broken_pkg', version='0.1',\n")
    code, lines = run({'ISAC_WS': str(ws)})
    assert code != 0 and len(lines) == 1
    assert 'colcon build failed' in lines[0] and 'broken_pkg' in lines[0]
