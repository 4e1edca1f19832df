"""Processes that end with their parent, so that a mission's process tree never outlives
whoever started it (a Dask worker killed mid-cell, a mission killed by SIGKILL or the OOM
killer, a closed terminal).

The chain a sweep/study cell relies on (``isac_tools.cells`` -> ``isac mission`` -> nodes):

- the worker starts ``isac mission`` with ``ISAC_PARENT_PID`` set to its own pid; the mission
  arms a :class:`ParentWatch` first thing: once its parent is gone (the process was re-parented)
  it stops its graph in order (bag closed) and exits. Polling ``getppid()`` does not depend on
  which thread of the parent forked, and with ``ISAC_PARENT_PID`` it also catches a parent that
  died before the watch was armed;
- the mission starts every node with :func:`preexec_die_with_parent` (Linux
  ``PR_SET_PDEATHSIG``, kept across exec): a node gets a signal from the kernel as soon as the
  mission dies, however it dies. The nodes run in sessions of their own (a terminal's Ctrl-C
  goes to the mission, which stops them in order), so nothing else would reach them. The
  kernel ties the signal to the parent *thread* that forked: the mission starts its nodes from
  its main thread, which lives as long as the mission.

Elsewhere than Linux ``PR_SET_PDEATHSIG`` is unavailable and only the watch remains.
"""
from __future__ import annotations

import ctypes
import os
import signal
import threading
from typing import Any, Callable, Optional

PR_SET_PDEATHSIG = 1            # <linux/prctl.h>
PARENT_PID_ENV = 'ISAC_PARENT_PID'


def _prctl() -> Optional[Callable[..., int]]:
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


def die_with_parent(sig: int = signal.SIGTERM) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent thread dies (Linux).
    Returns False where that is unavailable."""
    prctl = _prctl()
    return prctl is not None and prctl(PR_SET_PDEATHSIG, int(sig)) == 0


def preexec_die_with_parent(sig: int = signal.SIGKILL) -> Optional[Callable[[], None]]:
    """A ``subprocess.Popen`` ``preexec_fn``: the child gets ``sig`` when the calling thread (and
    so the calling process) dies. A parent that died between fork and ``prctl`` is caught by
    comparing ``getppid()`` with the pid taken before the fork. None where unavailable (Popen
    then runs no preexec_fn). The function only calls an already resolved ``prctl``."""
    prctl = _prctl()
    if prctl is None:
        return None
    parent, signum = os.getpid(), int(sig)

    def fn() -> None:
        prctl(PR_SET_PDEATHSIG, signum)
        if os.getppid() != parent:
            os.kill(os.getpid(), signum)
    return fn


def expected_parent() -> int:
    """The pid of the process that started this one: ``ISAC_PARENT_PID`` if the starter set it
    (then a parent that is already gone is noticed), else ``getppid()``."""
    try:
        return int(os.environ[PARENT_PID_ENV])
    except (KeyError, ValueError):
        return os.getppid()


class ParentWatch:
    """A daemon thread that calls ``on_lost(parent_pid)`` once, when this process's parent is gone
    (``getppid()`` no longer the expected parent: re-parented to init or a subreaper)."""

    def __init__(self, on_lost: Callable[[int], None], period_s: float = 0.25,
                 parent: Optional[int] = None) -> None:
        self.parent = expected_parent() if parent is None else parent
        self.on_lost = on_lost
        self.period_s = period_s
        self._stop = threading.Event()
        self.lost = False
        self.thread = threading.Thread(target=self._run, name='parent-watch', daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            if os.getppid() != self.parent:
                self.lost = True
                self.on_lost(self.parent)
                return
            self._stop.wait(self.period_s)

    def stop(self) -> None:
        self._stop.set()


class StopFlag:
    """A signal handler (and parent watch) that records why to stop; a spin loop polls ``reason``."""

    def __init__(self) -> None:
        self.reason = ''

    def __call__(self, signum: int, _frame: Any = None) -> None:
        self.reason = self.reason or signal.Signals(signum).name
