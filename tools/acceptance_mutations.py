#!/usr/bin/env python3
"""Mutation check of the plan acceptance test (docs/TESTING.md): disable each rule of
isac_planner/acceptance.py in turn (its one `if` replaced by `if False:`), run the acceptance
tests against the mutant, restore the file, and print the table (rule, the change, the tests that
failed). A rule whose mutant passes every test is a rule the suite does not check.

    ./isac exec python tools/acceptance_mutations.py [RULE ...]

The file is restored in a `finally` (and checked unchanged at the end); nothing is committed.
Cost: one pytest run per rule (the quick P1 plan, the P2 plan for the rotor rule; a mission for
the terminal rule's end-to-end test).
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = ROOT / 'ros2_ws/src/isac_planner/isac_planner/acceptance.py'
T = 'ros2_ws/src/isac_planner/test/'
P1 = [T + 'test_acceptance.py', T + 'test_plan.py::test_acceptance_refuses_the_p1_plan_changed_to_break_one_rule']
P2 = [T + 'test_plan_p2.py::test_acceptance_refuses_the_p2_plan_changed_to_break_one_rule']
# rule -> (the exact line disabled, the tests run against the mutant)
MUTATIONS = {
    'discretisation': ('    if dev[kdev] > opts.max_deviation_m:', P1),
    'terminal': ('    if term > opts.terminal_tol_m:',
                 P1 + ['tests/test_mission_infeasible.py::test_infeasible_plan_fails_the_mission_with_its_reason']),
    'speed': ('    if sp[ks] > vlim:', P1),
    'sensing': ('        if min_ratio < 1.0 - opts.gain_rel_tol:', P1),
    'rotor': ('        if ex.max() > 1e-9:', P2),
    'tilt': ('    if max_tilt >= opts.max_tilt_deg:', P1),
    'controls': ('    if not ctrl_ok:', P1),
    'diverged': ('    if xf is None or not np.all(np.isfinite(xf)):', P1),
}


def run(rule: str, original: str) -> list[str]:
    line, tests = MUTATIONS[rule]
    assert original.count(line + '\n') == 1, f'{rule}: the line {line.strip()!r} is not in {TARGET} once'
    mutant = original.replace(line + '\n', line[:len(line) - len(line.lstrip())] + 'if False:\n')
    TARGET.write_text(mutant)
    try:
        r = subprocess.run([sys.executable, '-m', 'pytest', '-q', '-rfE', '-p', 'no:cacheprovider',
                            *tests], cwd=ROOT, capture_output=True, text=True)
    finally:
        TARGET.write_text(original)
    failed = sorted(set(re.findall(r'^(?:FAILED|ERROR) (\S+)', r.stdout, re.M)))
    if r.returncode not in (0, 1):
        failed.append(f'(pytest exit {r.returncode})')
    return failed


def main(argv: list[str]) -> int:
    rules = argv or list(MUTATIONS)
    original = TARGET.read_text()
    rows = []
    try:
        for rule in rules:
            failed = run(rule, original)
            rows.append((rule, MUTATIONS[rule][0].strip(), failed))
            print(f'{rule}: {len(failed)} failed: {", ".join(failed) or "NONE"}', flush=True)
    finally:
        TARGET.write_text(original)
    assert TARGET.read_text() == original
    print('\n| rule | one-line change (`if False:`) | failing tests |\n|---|---|---|')
    for rule, line, failed in rows:
        print(f'| {rule} | `{line}` | ' + ('<br>'.join(f'`{f.split("::", 1)[-1]}`' for f in failed) or '**none**') + ' |')
    return 0 if all(f for _, _, f in rows) else 1


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
