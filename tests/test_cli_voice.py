"""One command-line voice: every `isac` subcommand and verb shows its defaults in --help,
usage errors are one line `isac <sub>: error: ...` with exit 2, bad input exits 2 and a
failed run 1, and the launcher's own verbs answer --help with 0. Bags written by the
project say `ros_distro: kilted`, and `bag info` takes the .mcap file or a mission folder."""
from __future__ import annotations

import importlib
import re
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from graph import ISAC, ROOT

import synthetic_bag as syn  # noqa: E402

from isac_bringup.cli import SUBCOMMANDS  # noqa: E402


def _pages() -> list[tuple[str, str, list[str]]]:
    """(name, module, argv before --help) of every subcommand and every verb of one."""
    out = []
    for name, (module, _h) in SUBCOMMANDS.items():
        out.append((name, module, []))
        mod = importlib.import_module(module)
        parser = getattr(mod, '_parser', None)
        if parser is not None:
            p = parser()
            subs = [a for a in p._actions if a.__class__.__name__ == '_SubParsersAction']
            for verb in (subs[0].choices if subs else {}):
                out.append((f'{name} {verb}', module, [verb]))
    return out


PAGES = _pages()


def _run_in_process(module: str, argv: list[str], capsys) -> tuple[int, str, str]:
    mod = importlib.import_module(module)
    try:
        code = mod.main(argv)
    except SystemExit as exc:
        code = exc.code
    cap = capsys.readouterr()
    return int(code or 0), cap.out, cap.err


def _option_blocks(text: str) -> list[tuple[str, str]]:
    """(option part, whole entry) of every option in an argparse help page."""
    blocks: list[list[str]] = []
    cur: list[str] | None = None
    for line in text.splitlines():
        if re.match(r'^  -\S', line):
            cur = [line]
            blocks.append(cur)
        elif cur is not None and re.match(r'^ {4,}\S', line):
            cur.append(line)
        else:
            cur = None
    out = []
    for b in blocks:
        opts = re.split(r'\s{2,}', b[0].strip(), maxsplit=1)[0]
        out.append((opts, ' '.join(x.strip() for x in b)))
    return out


@pytest.mark.parametrize('name,module,argv', PAGES, ids=[p[0] for p in PAGES])
def test_help_lists_every_default(name, module, argv, capsys):
    code, out, _err = _run_in_process(module, [*argv, '--help'], capsys)
    assert code == 0 and 'usage:' in out
    lacking = []
    for opts, entry in _option_blocks(out):
        takes_value = any(not tok.startswith('-') for tok in opts.replace(',', ' ').split())
        if takes_value and 'default' not in entry.lower() and 'required' not in entry.lower():
            lacking.append(opts)
    assert not lacking, f'isac {name} --help: options without a stated default: {lacking}'


@pytest.mark.parametrize('name,module,argv', PAGES, ids=[p[0] for p in PAGES])
def test_usage_error_is_one_line_exit_2(name, module, argv, capsys):
    code, _out, err = _run_in_process(module, [*argv, '--no-such-option'], capsys)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith(f'isac {name.split()[0]}') and ': error: ' in lines[0], lines[0]


def test_choices_are_shown(capsys):
    _c, out, _e = _run_in_process('isac_bringup.mission', ['--help'], capsys)
    assert '{P0,P1,P2}' in out and '{planned,online}' in out
    _c, out, _e = _run_in_process('isac_tools.sweep', ['--help'], capsys)
    assert '{P0,P1,P2}' in out


def _isac(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([ISAC, *args], capture_output=True, text=True, timeout=300, cwd=ROOT)


def test_error_paths_exit_codes_and_format(tmp_path):
    partial = syn.write_bag(tmp_path / 'partial', topics={'/isac/scenario'})
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a directory')
    missing = str(tmp_path / 'missing')
    cases = [
        (('nosuch',), 2, 'isac: error:'),
        (('analyze', missing), 2, 'isac analyze: error:'),
        (('bag', 'info', missing), 2, 'isac bag info: error:'),
        (('compare', missing), 2, 'isac compare: error:'),
        (('table', missing), 2, 'isac table: error:'),
        (('beamform', '--x', 'nan', '--y', '0'), 2, 'isac beamform: error:'),
        (('mission', '--scheme', 'P9', '--out', str(tmp_path / 'never')), 2, 'isac mission: error:'),
        (('run',), 2, 'isac run: error:'),
        (('run', 'no_such_pkg', 'x'), 2, 'isac run: error:'),
        # bad input, refused before the bag is read: the output directory cannot be created
        (('analyze', str(partial), '--out', str(blocker / 'out')), 2, 'isac analyze: error:'),
    ]
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda c: _isac(*c[0]), cases))
    for (args, code, prefix), r in zip(cases, results):
        lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith('warning:')]
        assert r.returncode == code, (args, r.returncode, r.stderr)
        assert len(lines) == 1 and lines[0].startswith(prefix), (args, r.stderr)
        assert 'Traceback' not in r.stderr
    assert not (tmp_path / 'never').exists()


def test_launcher_verbs_answer_help():
    with ThreadPoolExecutor(3) as pool:
        results = list(pool.map(lambda a: _isac(*a), [('run', '--help'), ('exec', '--help'), ('--help',)]))
    for r in results:
        assert r.returncode == 0 and 'usage: isac' in r.stdout, r.stdout + r.stderr


def test_recorded_bags_say_kilted_and_bag_info_takes_the_mcap_or_the_mission(tmp_path, capsys):
    from rosbags.typesys import Stores, get_typestore

    from isac_analysis.bag_io import BagWriter
    mission = tmp_path / 'mission'
    mission.mkdir()
    ts = get_typestore(Stores.ROS2_KILTED)
    with BagWriter(mission / 'bag', 'mcap') as w:
        w.add_topic('/chatter', 'std_msgs/msg/String')
        for k in range(3):
            w.write('/chatter', 10**9 * (k + 1), ts.serialize_cdr(ts.types['std_msgs/msg/String'](data=f'm{k}'),
                                                                    'std_msgs/msg/String'))
    import yaml
    meta = yaml.safe_load((mission / 'bag' / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['ros_distro'] == 'kilted'
    mcap = next((mission / 'bag').glob('*.mcap'))
    for target in (mission, mcap, mission / 'bag'):
        code, out, err = _run_in_process('isac_tools.ros2cli.bag', ['info', str(target)], capsys)
        assert code == 0, err
        assert re.search(r'^ROS Distro:\s+kilted$', out, re.M) and 'Count: 3' in out, out
