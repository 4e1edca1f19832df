"""The soak's measurement helpers (bench/soak.py) against what a test process does to itself or to
a child: fds and threads it opens, memory it touches, a lock it holds, a domain it reserves, a
bag it truncates; and its refusal of bad arguments. No mission is run here (`make soak` does)."""
import fcntl
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / 'bench'))
import soak  # noqa: E402

CHILD = r'''
import os, sys, threading
hold, stop = [], threading.Event()
print('ready', flush=True)
for line in sys.stdin:
    word, n = line.split()
    for _ in range(int(n)):
        if word == 'pipe':
            hold.extend(os.pipe())
        elif word == 'thread':
            t = threading.Thread(target=stop.wait); t.start(); hold.append(t)
        elif word == 'mb':
            hold.append(bytearray(os.urandom(1 << 20)))
    print('done', flush=True)
'''


def test_proc_sample_follows_what_a_child_opens():
    child = subprocess.Popen([sys.executable, '-c', CHILD], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == 'ready'
        before = soak.proc_sample(child.pid)
        for command in ('pipe 5', 'thread 3', 'mb 40'):
            child.stdin.write(command + '\n')
            child.stdin.flush()
            assert child.stdout.readline().strip() == 'done'
        after = soak.proc_sample(child.pid)
        assert after['fds'] - before['fds'] == 10          # five pipes, two ends each
        assert after['threads'] - before['threads'] == 3
        assert 38.0 <= after['rss_mb'] - before['rss_mb'] <= 60.0   # 40 MB of random bytes, resident
    finally:
        child.kill()
        child.wait()


def test_unheld_segments_sees_a_released_lock(tmp_path):
    name = f'fastdds_soaktest{os.getpid()}'
    files = [Path('/dev/shm') / name, Path('/dev/shm') / f'{name}_el']
    try:
        for f in files:
            f.write_bytes(b'')
        names = {f.name for f in files}
        with open(files[1], 'rb') as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            assert name not in soak.unheld_segments(names)   # held: a live participant's
            fcntl.flock(lock, fcntl.LOCK_UN)
        assert soak.unheld_segments(names) == [name]           # released: left behind
    finally:
        for f in files:
            f.unlink(missing_ok=True)
    assert soak.shm_group('sem.fastdds_port7663_mutex') == 'fastdds_port7663'
    assert soak.shm_port_domain('fastdds_port7663') == 1 and soak.shm_port_domain(name) is None
    assert soak.shm_port_domain('fastdds_port7014') is None   # below domain 0's ports


def test_domain_held_follows_the_reservation():
    from isac_bringup.domains import MAX_DOMAIN_ID, reserve_domain
    domain, sock = reserve_domain(range(MAX_DOMAIN_ID, 101, -1))
    assert soak.domain_held(domain)
    sock.close()
    assert not soak.domain_held(domain)


def test_pids_mentioning_and_slope(tmp_path):
    marker = str(tmp_path / 'marker-arg')
    child = subprocess.Popen([sys.executable, '-c', 'import sys; sys.stdin.read()', marker], stdin=subprocess.PIPE)
    try:
        # a vfork'ed child releases its parent inside execve, before the kernel has set up its new
        # argv: /proc/PID/cmdline can be empty for an instant after Popen returns; wait for it
        deadline = time.monotonic() + 30.0
        while (found := soak.pids_mentioning(marker)) != [child.pid] and time.monotonic() < deadline:
            time.sleep(0.01)
        assert found == [child.pid]
    finally:
        child.kill()
        child.wait()
    assert soak.pids_mentioning(marker) == []
    assert soak.slope([0, 1, 2, 3], [1.0, 3.0, 5.0, 7.0]) == pytest.approx(2.0)
    assert soak.slope([0, 1, 2], [4, 4, 4]) == 0.0 and soak.slope([0], [9]) == 0.0


def test_check_bag_reads_a_bag_and_refuses_a_truncated_one(tmp_path):
    from synthetic_bag import write_bag
    bag = write_bag(tmp_path / 'bag')
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:   # the count the soak must find: every message of the bag
        expected = sum(c.msgcount for c in reader.connections)
    result = soak.check_bag(bag)
    assert result['readable'] and result['messages'] == expected > 0, result
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    mcap.write_bytes(data[:len(data) // 2])   # a bag whose writer died mid-file
    result = soak.check_bag(bag)
    assert not result['readable'] and result['error'], result


@pytest.mark.parametrize('args,expect', [
    (['--minutes', '0', '--out', 'x'], '--minutes must be a finite number > 0'),
    (['--minutes', 'nan', '--out', 'x'], '--minutes must be a finite number > 0'),
    (['--request-interval', '-1', '--out', 'x'], '--request-interval must be a finite number >= 0'),
    (['--warmup', '-1', '--out', 'x'], '--warmup must be >= 0'),
    (['--minutes', '1'], 'required: --out'),
])
def test_bad_arguments_one_line_exit_2(args, expect, capsys):
    with pytest.raises(SystemExit) as exc:
        soak.parse_args(args)
    err = capsys.readouterr().err
    assert exc.value.code == 2 and expect in err and err.count('\n') == 1, err


def test_out_must_be_a_new_or_empty_directory(tmp_path, capsys):
    (tmp_path / 'file').write_text('')
    for out in (tmp_path / 'file', tmp_path):
        with pytest.raises(SystemExit) as exc:
            soak.parse_args(['--out', str(out)])
        assert exc.value.code == 2
    assert capsys.readouterr().err.count('\n') == 2
