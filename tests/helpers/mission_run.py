"""Running `./isac mission` from a test: the command, the cheap planner settings, and reading
a bag back with its own definitions."""
from __future__ import annotations

import contextlib
import io
import os
import subprocess
from pathlib import Path

import yaml

from graph import ROOT, isac_env

ISAC = str(ROOT / 'isac')
FAST = {'planner': {'ros__parameters': {'max_outer_iterations': 1}}}   # one Algorithm 1 iteration


def run_isac(*args: str, timeout: float = 900, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([ISAC, *args], capture_output=True, text=True, timeout=timeout, env=isac_env(), **kw)


def run_in_process(args: list[str], cwd: Path | None = None) -> subprocess.CompletedProcess:
    """``isac ARGS`` through ``isac_bringup.cli.main`` in this process (what ``./isac`` runs after its
    bootstrap): exit code, stdout, stderr, as ``run_isac`` gives them. For commands refused before
    anything starts: ~1.5 s of CPU less per call than a new interpreter, the same refusal code
    (tests/test_refuse_before_start.py compares both on one case of each command)."""
    from isac_bringup import cli
    out, err = io.StringIO(), io.StringIO()
    here = os.getcwd()
    if cwd is not None:
        os.chdir(cwd)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(list(args))
            except SystemExit as exc:       # argparse's usage errors
                code = exc.code if isinstance(exc.code, int) else 1
    finally:
        os.chdir(here)
    return subprocess.CompletedProcess([ISAC, *args], code, out.getvalue(), err.getvalue())


def fast_params(tmp_path: Path) -> str:
    p = tmp_path / 'fast.yaml'
    p.write_text(yaml.safe_dump(FAST))
    return str(p)


def last_message(reader, topic: str):
    """The last message on ``topic``, decoded with the bag's own definitions."""
    conns = [c for c in reader.connections if c.topic == topic]
    msg = None
    for conn, _t, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
    assert msg is not None, topic
    return msg
