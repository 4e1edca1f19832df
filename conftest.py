"""Suite-wide measurement hook (every test directory): with ISAC_TEST_CPU_LOG=FILE set, each test's CPU
seconds (this process plus the children it reaped: the nodes and CLIs it started) are appended to FILE
as JSON lines, to see where the suite's CPU goes (docs/TESTING.md, "Where the suite's time goes")."""
from __future__ import annotations

import json
import os
import resource
import time

import pytest

_LOG = os.environ.get('ISAC_TEST_CPU_LOG')


def _cpu() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


if _LOG:
    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        cpu0, wall0 = _cpu(), time.monotonic()
        yield
        with open(_LOG, 'a') as f:
            f.write(json.dumps({'test': item.nodeid, 'cpu_s': round(_cpu() - cpu0, 3),
                                'wall_s': round(time.monotonic() - wall0, 3)}) + '\n')
