#!/usr/bin/env python3
"""Run every benchmark in turn (`make bench`); each prints its own figures. Pass extra
arguments to one of them with e.g. `make bench BENCH=dynamics`."""
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ORDER = ['dynamics', 'beamformer', 'planner']

if __name__ == '__main__':
    only = os.environ.get('BENCH')
    failed = []
    for name in ([only] if only else ORDER):
        print(f'===== bench_{name} =====', flush=True)
        if subprocess.call([sys.executable, str(HERE / f'bench_{name}.py')]) != 0:
            failed.append(name)
    sys.exit(1 if failed else 0)
