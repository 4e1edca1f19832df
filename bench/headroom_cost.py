#!/usr/bin/env python3
"""Planned-rate cost of the planning envelope (authority headroom, issue 27 item 2).

Plans each (scheme, threshold) twice in this process, one plan at a time: with the default
options (the headroom on) and with the planning envelope opened to the physical one
(``PlannerOptions.without_headroom()``), and prints per plan the planned R_ave, the acceptance
test's outcome, the peak rotor speed squared over xi_max^2 (P2; P1: the thrust of the attack angle,
1 / cos(chi), over the vehicle's max_thrust_to_weight) and the peak tilt (P2) / attack angle (P1),
then the cost 1 - R_ave(headroom) / R_ave(physical).

Usage (repo root):  ./isac exec python bench/headroom_cost.py --scenario quick --schemes P1 P2 \
                        --theta-th-dbm -40 -25 -15 [--json out.json]
Prints figures; it is not a timed test.
"""
from __future__ import annotations

import argparse
import json
import math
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


def envelope_use(scn, scheme: str, res) -> tuple[float, float]:
    """(peak thrust use over the physical maximum, peak tilt [deg]) of a plan (its acceptance figures)."""
    vp = scn.vehicle_params()
    c = res.constraints
    if scheme == 'P2':
        return float(c.max_rotor_sq_hover) / vp.max_thrust_to_weight, float(c.max_tilt_deg)
    chi = math.radians(float(c.max_tilt_deg))
    return 1.0 / math.cos(chi) / vp.max_thrust_to_weight, float(c.max_tilt_deg)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='quick')
    ap.add_argument('--schemes', nargs='+', default=['P1', 'P2'])
    ap.add_argument('--theta-th-dbm', nargs='+', type=float, default=[-40.0])
    ap.add_argument('--variants', nargs='+', default=['physical', 'headroom'], choices=['physical', 'headroom'])
    ap.add_argument('--rotor-fraction', type=float, default=None,
                    help='headroom variant: plan_rotor_fraction (default: the PlannerOptions default)')
    ap.add_argument('--tilt-deg', type=float, default=None,
                    help='headroom variant: plan_max_tilt_deg (default: the PlannerOptions default)')
    ap.add_argument('--json', default=None, help='append one JSON line per plan to this file')
    a = ap.parse_args(argv)
    base = load_scenario(a.scenario)
    head = PlannerOptions()
    if a.rotor_fraction is not None:
        head = head.replace(plan_rotor_fraction=a.rotor_fraction)
    if a.tilt_deg is not None:
        head = head.replace(plan_max_tilt_deg=a.tilt_deg)
    opts = {'headroom': head, 'physical': head.without_headroom()}
    print(f'headroom: plan_rotor_fraction {head.plan_rotor_fraction:g}, plan_max_tilt_deg '
          f'{head.plan_max_tilt_deg:g}', flush=True)
    rows = []
    for th in a.theta_th_dbm:
        scn = base.with_threshold(dbm_to_w(th))
        for scheme in a.schemes:
            rate = {}
            for variant in a.variants:
                t0 = time.perf_counter()
                res = plan(scn, scheme, opts[variant])
                wall = time.perf_counter() - t0
                thrust, tilt = envelope_use(scn, scheme, res)
                rate[variant] = res.avg_rate
                row = dict(scenario=a.scenario, scheme=scheme, theta_th_dbm=th, variant=variant,
                           rotor_fraction=opts[variant].plan_rotor_fraction,
                           tilt_limit_deg=opts[variant].plan_max_tilt_deg,
                           avg_rate=res.avg_rate, success=bool(res.success), thrust_use=thrust, tilt_deg=tilt,
                           wall_s=wall, load1=os.getloadavg()[0], message=res.message)
                rows.append(row)
                print(f'{a.scenario} {scheme} {th:g} dBm {variant:9s} R_ave {res.avg_rate:.4f} '
                      f'ok {res.success} thrust/max {thrust:.4f} tilt {tilt:.2f} deg '
                      f'({wall:.0f} s, load {row["load1"]:.1f})', flush=True)
                if a.json:
                    with open(a.json, 'a', encoding='utf-8') as fh:
                        fh.write(json.dumps(row) + '\n')
            if len(rate) == 2:
                print(f'  cost {100.0 * (1.0 - rate["headroom"] / rate["physical"]):.3f} %', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
