#!/usr/bin/env python3
"""Replan benchmark: wall time of one receding-horizon window replan (isac_planner.receding) at
H = 10 slots for P1 and P2 on a scenario (default: the paper's, 60 slots of 0.5 s), warm-started
from the plan in force (shifted) and cold (the initial trajectory of the window), median and p95.

The plan in force: by default (``--plan initial``) the initial trajectory of isac_planner.initial
with fixed beams (maximum-ratio beams to the users and an isotropic radar covariance, half of
P_max each, at each slot's start) and the sensing threshold 1 dB below its weakest gain, so the
gain constraint (38c) is near-active; ``--plan full`` plans it with Algorithm 1 first (minutes
on the paper scenario).  The window problem has the same size either way (H slots of K RK4 steps).
Each replan starts from the plan's state at a boundary pushed by ``--push`` (m, m/s), as the wind
does, at ``--boundaries`` slot boundaries spread over the mission; the real-time options of the
planner node (isac_planner.receding.window_options, ``--sqp-maxiter``, default = the node's 10).

Usage (repo root): ./isac exec python bench/bench_replan.py [--scenario paper] [--schemes P1 P2]
Prints figures; it is not a timed test.  On a loaded machine say so next to the numbers.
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

import numpy as np  # noqa: E402

from isac_beamformer import channel  # noqa: E402
from isac_common.scenario import load_scenario  # noqa: E402
from isac_planner import PlannerOptions, plan  # noqa: E402
from isac_planner import receding as rc  # noqa: E402
from isac_planner.algorithm1 import steps_per_slot  # noqa: E402
from isac_planner.initial import initial_controls  # noqa: E402
from isac_planner.planner import make_model  # noqa: E402
from isac_planner.trajectory import TrajectoryProblem  # noqa: E402
from uav_dynamics_sim.integrate import rollout  # noqa: E402


def plan_in_force(scn, scheme, how):
    model, x0 = make_model(scn, scheme)
    K = steps_per_slot(scn)
    if how == 'full':
        res = plan(scn, scheme, PlannerOptions(max_outer_iterations=2))
        return scn, model, K, rc.initial_plan_in_force(res)
    u0, _ = initial_controls(scn, model, x0, K, PlannerOptions())
    x = rollout(model, x0, u0, scn.slot_duration_s, K).x
    beams = channel.maximum_ratio_schedule(x[::K][:-1, :2], scn)
    g = TrajectoryProblem(scn, model, x0, beams, K).evaluate(u0, sensitivities=False).gains
    scn = scn.with_threshold(float(g.min()) * 10 ** -0.1)
    return scn, model, K, rc.PlanInForce(scheme, 0, 0, x0, u0, beams)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='paper')
    ap.add_argument('--schemes', nargs='+', default=['P1', 'P2'])
    ap.add_argument('--horizon', type=int, default=10, help='window H [slots]')
    ap.add_argument('--boundaries', type=int, default=8, help='replans per scheme and start kind')
    ap.add_argument('--push', type=float, nargs=2, default=(1.5, 0.5), help='state push: metres, m/s')
    ap.add_argument('--sqp-maxiter', type=int, default=10)
    ap.add_argument('--plan', choices=('initial', 'full'), default='initial')
    ap.add_argument('--json', default=None, help='also write the figures to this file')
    a = ap.parse_args()
    base = load_scenario(a.scenario)
    opts = rc.window_options(PlannerOptions(), a.sqp_maxiter)
    rows = []
    for scheme in a.schemes:
        scn, model, K, pif = plan_in_force(base, scheme, a.plan)
        nominal = pif.boundary_states(model, scn.slot_duration_s, K)
        # as the planner's replan session: a 6-DoF revision's tail tracks revision 0 (receding.TailTracker)
        tail = rc.tail_tracker(model, pif, scn.slot_duration_s, K) if model.nx == 10 else None
        P = scn.num_slots
        firsts = np.unique(np.linspace(1, P - a.horizon, a.boundaries).round().astype(int))
        rng = np.random.default_rng(0)
        for warm in (True, False):
            lat, ok, nit = [], 0, []
            for f in firsts:
                x = nominal[f].copy()
                d = rng.normal(size=2)
                x[0:2] += a.push[0] * d / np.linalg.norm(d)
                x[2:4] += a.push[1] * d / np.linalg.norm(d)
                t0 = time.perf_counter()
                r = rc.replan_window(scn, model, pif, nominal, x, int(f), a.horizon, opts, warm=warm, tail=tail)
                lat.append(time.perf_counter() - t0)
                ok += bool(r.success)
                nit.append(r.nit)
            row = dict(scheme=scheme, start='warm' if warm else 'cold', horizon=a.horizon, replans=len(lat),
                       feasible=ok, median_s=float(np.median(lat)), p95_s=float(np.percentile(lat, 95)),
                       max_s=float(np.max(lat)), median_sqp_iterations=float(np.median(nit)))
            rows.append(row)
            print(f'{scheme} {row["start"]:4s} H={a.horizon}: {row["replans"]} replans ({ok} feasible), latency '
                  f'median {row["median_s"]:.3f} s, p95 {row["p95_s"]:.3f} s, max {row["max_s"]:.3f} s, '
                  f'SQP iterations median {row["median_sqp_iterations"]:.0f}', flush=True)
    print(f'({a.scenario}, K = {steps_per_slot(base)} RK4 steps per slot, plan in force: {a.plan}, '
          f'{os.cpu_count()} cores; latencies include the acceptance re-integration)')
    if a.json:
        with open(a.json, 'w') as fh:
            json.dump(rows, fh, indent=1)


if __name__ == '__main__':
    main()
