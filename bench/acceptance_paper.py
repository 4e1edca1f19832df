#!/usr/bin/env python3
"""Acceptance of the P1 / P2 plans on a scenario at several thresholds (default: the paper
scenario at Theta_th = -40, -25, -15 dBm), outside the test suite (minutes per plan).

For each plan: success (the planner's acceptance test on the 10x finer re-integration), R_ave,
wall time, and the acceptance figures (rotor speeds squared in hover units, tilt, distance of
the fine re-integration from the plan, speed, gain margin, terminal error); a failed plan prints
each failed constraint with where and by how much.

Usage (repo root):
  PYTHONPATH=ros2_ws/src/isac_common:ros2_ws/src/uav_dynamics_sim:ros2_ws/src/isac_beamformer:ros2_ws/src/isac_planner \\
      .venv/bin/python bench/acceptance_paper.py [--scenario paper] [--schemes P1 P2] [--thresholds -40 -25 -15]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _pkg in ('isac_common', 'uav_dynamics_sim', 'isac_beamformer', 'isac_planner'):
    _p = os.path.join(_ROOT, 'ros2_ws', 'src', _pkg)
    if _p not in sys.path:
        sys.path.insert(0, _p)

from isac_common.scenario import load_scenario  # noqa: E402
from isac_common.units import dbm_to_w  # noqa: E402
from isac_planner import PlannerOptions, plan  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='paper')
    ap.add_argument('--schemes', nargs='+', default=['P1', 'P2'])
    ap.add_argument('--thresholds', nargs='+', type=float, default=[-40.0, -25.0, -15.0])
    ap.add_argument('--json', default='', help='also write the rows to this JSON file')
    a = ap.parse_args()
    base = load_scenario(a.scenario)
    rows = []
    for th in a.thresholds:
        scn = base.with_threshold(dbm_to_w(th))
        for scheme in a.schemes:
            t0 = time.perf_counter()
            res = plan(scn, scheme, PlannerOptions())
            wall = time.perf_counter() - t0
            c = res.constraints
            row = dict(scenario=scn.name, theta_dbm=th, scheme=scheme, success=res.success, status=res.status,
                       avg_rate=res.avg_rate, wall_s=wall, timings=res.timings, message=res.message,
                       max_rotor_sq_hover=c.max_rotor_sq_hover, min_rotor_sq_hover=c.min_rotor_sq_hover,
                       max_tilt_deg=c.max_tilt_deg, max_deviation_m=c.max_deviation_m, max_speed=c.max_speed,
                       min_gain_margin_db=c.min_gain_margin_db, terminal_error_m=c.terminal_error_m,
                       violations=list(c.violation_texts), log=list(res.info.get('log', [])),
                       load_average=os.getloadavg())
            rows.append(row)
            print(f'{scn.name} {th:g} dBm {scheme}: success {res.success}  R_ave {res.avg_rate:.5f}  '
                  f'{wall:.1f} s (beamforming {res.timings["beamforming_s"]:.1f} s, trajectory '
                  f'{res.timings["trajectory_s"]:.1f} s)\n'
                  f'    xi^2 [{c.min_rotor_sq_hover:.4g}, {c.max_rotor_sq_hover:.4g}] x hover, tilt '
                  f'{c.max_tilt_deg:.2f} deg, {c.max_deviation_m:.3g} m from the plan at '
                  f'{c.acceptance_step_s * 1e3:g} ms, speed {c.max_speed:.4f} m/s, gain margin '
                  f'{c.min_gain_margin_db:.3g} dB, terminal {c.terminal_error_m:.3g} m, load average '
                  f'{os.getloadavg()[0]:.1f}\n    {res.message}', flush=True)
            for line in res.info.get('log', []):
                print(f'      {line[:400]}', flush=True)
    if a.json:
        with open(a.json, 'w') as fh:
            json.dump(rows, fh, indent=2, default=float)
    return 0


if __name__ == '__main__':
    sys.exit(main())
