#!/usr/bin/env python3
"""Planner benchmark: wall time per phase (initial fit, beamforming, trajectory) and total, and the
planned R_ave, for P0, P1 and P2 on a scenario (default: the paper's, 60 slots, 30 s).

Usage (repo root):
  PYTHONPATH=ros2_ws/src/isac_common:ros2_ws/src/uav_dynamics_sim:ros2_ws/src/isac_beamformer:ros2_ws/src/isac_planner \
      .venv/bin/python bench/bench_planner.py [--scenario paper] [--schemes P0 P1 P2] [--max-outer 6] \
      [--compare-ref COMMIT]
``--compare-ref COMMIT`` also plans each scheme with the isac_planner package of an older commit
(extracted with ``git archive`` and imported as ``isac_planner_ref``) in the same process, right
after the current one, and prints the wall-time ratio: on a loaded machine only the ratio means
something.  Prints figures; it is not a timed test.
"""
from __future__ import annotations

import argparse
import importlib
import io
import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _pkg in ('isac_common', 'uav_dynamics_sim', 'isac_beamformer', 'isac_planner'):
    _p = os.path.join(_ROOT, 'ros2_ws', 'src', _pkg)
    if _p not in sys.path:
        sys.path.insert(0, _p)

import numpy as np  # noqa: E402

from isac_beamformer import channel  # noqa: E402
from isac_common.scenario import load_scenario  # noqa: E402
from isac_planner import PenaltyOptions, PlannerOptions, plan, schemes  # noqa: E402
from isac_planner.fast_channel import SlotChannel  # noqa: E402
from isac_planner.planner import steps_per_slot  # noqa: E402


def channel_eval_timing(scn, repeats: int = 10) -> dict:
    """Per-evaluation time of the trajectory problem's rates (11) / gains (12) with gradients on the
    P x (K+1) slot grids: reference isac_beamformer.channel on repeated beams vs the compiled
    per-slot SlotChannel (random power-normalised beams, random positions; best of ``repeats``)."""
    rng = np.random.default_rng(0)
    P, M, N, K = scn.num_slots, scn.num_users, scn.num_antennas, steps_per_slot(scn)
    W = rng.standard_normal((P, M, N)) + 1j * rng.standard_normal((P, M, N))
    B = rng.standard_normal((P, N, 3)) + 1j * rng.standard_normal((P, N, 3))
    Gd = B @ B.conj().transpose(0, 2, 1)
    scale = scn.p_max_w / (np.sum(np.abs(W) ** 2, axis=(1, 2)) + np.trace(Gd, axis1=1, axis2=2).real)
    W *= np.sqrt(scale)[:, None, None]
    Gd *= scale[:, None, None]
    slot = np.repeat(np.arange(P), K + 1)
    lo, hi = scn.users.min(axis=0) - 100.0, scn.users.max(axis=0) + 100.0
    pos = rng.uniform(lo, hi, (slot.size, 2))
    Wr, Gr = W[slot], Gd[slot]

    def ref():
        channel.weighted_sum_rate_and_gradient(pos, Wr, Gr, scn)
        channel.beam_pattern_gains_and_gradients(pos, Wr, Gr, scn)

    fc = SlotChannel(scn, W, Gd)

    def fast():
        fc.weighted_sum_rate_and_gradient(pos, slot)
        fc.beam_pattern_gains_and_gradients(pos, slot)

    def best(fn):
        fn()
        ts = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            fn()
            ts.append(time.perf_counter() - t0)
        return min(ts)

    t_ref, t_fast = best(ref), best(fast)
    return dict(points=int(slot.size), ref_ms=1e3 * t_ref, fast_ms=1e3 * t_fast, speedup=t_ref / t_fast,
                compiled=fc.compiled)


def reference_planner(commit: str):
    """The isac_planner package of ``commit`` as module ``isac_planner_ref`` (relative imports only)."""
    data = subprocess.run(['git', '-C', _ROOT, 'archive', commit, 'ros2_ws/src/isac_planner/isac_planner'],
                          check=True, capture_output=True).stdout
    tmp = tempfile.mkdtemp(prefix='planner_ref_')
    with tarfile.open(fileobj=io.BytesIO(data)) as tf:
        tf.extractall(tmp)
    os.rename(os.path.join(tmp, 'ros2_ws/src/isac_planner/isac_planner'), os.path.join(tmp, 'isac_planner_ref'))
    sys.path.insert(0, tmp)
    return importlib.import_module('isac_planner_ref')


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='paper')
    ap.add_argument('--schemes', nargs='+', default=list(schemes.names()), choices=schemes.names())
    ap.add_argument('--max-outer', type=int, default=PlannerOptions().max_outer_iterations)
    ap.add_argument('--sqp-maxiter', type=int, default=PlannerOptions().sqp_maxiter)
    ap.add_argument('--penalty-rounds', type=int, default=PenaltyOptions().max_penalty_rounds)
    ap.add_argument('--json', default='', help='also write the figures to this JSON file')
    ap.add_argument('--verbose', action='store_true', help='print every outer-iteration progress report')
    ap.add_argument('--compare-ref', default='', metavar='COMMIT',
                    help='also run the planner of this commit, same process, and print the time ratio')
    a = ap.parse_args()
    scn = load_scenario(a.scenario)
    opts = PlannerOptions(max_outer_iterations=a.max_outer, sqp_maxiter=a.sqp_maxiter,
                          penalty=PenaltyOptions(max_penalty_rounds=a.penalty_rounds))
    print(f'scenario {scn.name}: {scn.num_slots} slots, {scn.horizon_s} s, cores {os.cpu_count()}', flush=True)
    ct = channel_eval_timing(scn)
    print(f'channel evaluation ({ct["points"]} slot-grid points, rates + gains + gradients): '
          f'reference {ct["ref_ms"]:.2f} ms, SlotChannel {ct["fast_ms"]:.3f} ms '
          f'(compiled {ct["compiled"]}), x{ct["speedup"]:.0f}', flush=True)
    rows = []
    for scheme in a.schemes:
        def cb(p, _s=scheme):
            if a.verbose and p.phase in ('beamforming', 'done', 'init'):
                print(f'  [{_s} {p.elapsed_s:7.1f}s] {p.phase} outer {p.outer}: R_ave {p.avg_rate:.5f} {p.message[:120]}',
                      flush=True)
        t0 = time.perf_counter()
        res = plan(scn, scheme, opts, on_progress=cb)
        wall = time.perf_counter() - t0
        c = res.constraints
        row = dict(scheme=scheme, avg_rate=res.avg_rate, history=res.avg_rate_history, nit=res.nit,
                   status=res.status, success=res.success, message=res.message, wall_s=wall,
                   init_s=res.timings.get('init_s', 0.0), beamforming_s=res.timings['beamforming_s'],
                   trajectory_s=res.timings['trajectory_s'], terminal_error_m=c.terminal_error_m,
                   max_speed=c.max_speed, min_gain_margin_db=c.min_gain_margin_db)
        if c.max_deviation_m == c.max_deviation_m:      # dynamic schemes: the acceptance figures
            row.update(max_rotor_sq_hover=c.max_rotor_sq_hover, min_rotor_sq_hover=c.min_rotor_sq_hover,
                       max_tilt_deg=c.max_tilt_deg, max_deviation_m=c.max_deviation_m)
            print(f'    acceptance ({c.acceptance_step_s * 1e3:g} ms re-integration): xi^2 in '
                  f'[{c.min_rotor_sq_hover:.4g}, {c.max_rotor_sq_hover:.4g}] x hover, tilt {c.max_tilt_deg:.2f} deg, '
                  f'{c.max_deviation_m:.3g} m from the plan', flush=True)
        if a.compare_ref:
            ref = reference_planner(a.compare_ref)
            ropts = ref.PlannerOptions(max_outer_iterations=a.max_outer, sqp_maxiter=a.sqp_maxiter,
                                       penalty=ref.PenaltyOptions(max_penalty_rounds=a.penalty_rounds))
            t0 = time.perf_counter()
            rres = ref.plan(scn, scheme, ropts)
            rwall = time.perf_counter() - t0
            row.update(ref_commit=a.compare_ref, ref_wall_s=rwall, ref_avg_rate=rres.avg_rate,
                       ref_message=rres.message, ratio=wall / rwall)
            print(f'    reference {a.compare_ref}: total {rwall:.1f} s (R_ave {rres.avg_rate:.5f}, {rres.message[:160]}); '
                  f'this / reference = {wall / rwall:.2f}', flush=True)
        rows.append(row)
        print(f'{scheme}: R_ave {res.avg_rate:.5f} bit/s/Hz  outer {res.nit}  status {res.status} '
              f'success {res.success}\n    time: init {row["init_s"]:.1f} s, beamforming {row["beamforming_s"]:.1f} s, '
              f'trajectory {row["trajectory_s"]:.1f} s, total {wall:.1f} s\n'
              f'    terminal error {c.terminal_error_m:.3g} m, max speed {c.max_speed:.4f} m/s, '
              f'min gain margin {c.min_gain_margin_db:.3g} dB\n    history {[round(h, 5) for h in res.avg_rate_history]}'
              f'\n    {res.message}', flush=True)
    if a.json:
        with open(a.json, 'w') as fh:
            json.dump(rows, fh, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
