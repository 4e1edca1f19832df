"""Running `./isac mission` from a test: the command, the cheap planner settings, and reading
a bag back with its own definitions."""
from __future__ import annotations

import subprocess
from pathlib import Path

import yaml

from graph import ROOT, isac_env

ISAC = str(ROOT / 'isac')
FAST = {'planner': {'ros__parameters': {'max_outer_iterations': 1}}}   # one Algorithm 1 iteration


def run_isac(*args: str, timeout: float = 900, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([ISAC, *args], capture_output=True, text=True, timeout=timeout, env=isac_env(), **kw)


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
