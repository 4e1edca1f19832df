#!/usr/bin/env python3
"""Benchmark of the slot beamformer (paper (P2.5)^(k), Section III-A) on the paper scenario.

Prints, in one run on this machine:
- the fast solver (isac_beamformer.slot_solver): median wall time per SDP and per converged slot;
- the obvious implementation: the full complex SDP of (P2.5)^(k) (all M users + G_d, N x N
  Hermitian blocks) rebuilt with cvxpy at every SCA iteration and solved by Clarabel, with the
  same start, scaling, Proposition 1 reconstruction and stopping rule;
- the objective comparison, and a 60-slot schedule on 2 workers;
- cold slot-integrated solves (beams held over a 51-point slot path of 15 m, (12) at every point,
  slot-average objective) against the old single-point solve (cvxpy-built (P2.5)^(k), the code
  before the direct Clarabel backend) at the slot's first point, in the same run: median, p95 and
  the ratio (the machine is shared, so only ratios of the same run mean anything), and against the
  slot solver with SDP steps only (no beam-space first step, polish or user guess; --no-prev skips it);
  with --baseline also against the slot solver before the sensing-constrained polish (CPU and wall
  seconds, conic solves, rate differences on the same slots).

Run: PYTHONPATH=ros2_ws/src/isac_common:ros2_ws/src/uav_dynamics_sim:ros2_ws/src/isac_beamformer .venv/bin/python bench/bench_beamformer.py
     [--obvious-positions K] [--positions K] [--no-schedule] [--slots K] [--theta-th W] [--only-slots]
     [--no-prev] [--baseline]
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

# one BLAS thread, as in the schedule's workers: OpenBLAS threads spinning on these small matrices
# only add CPU time on a shared 2-core machine
for _var in ('OMP_NUM_THREADS', 'OPENBLAS_NUM_THREADS', 'MKL_NUM_THREADS'):
    os.environ.setdefault(_var, '1')

ROOT = Path(__file__).resolve().parents[1]
for p in ('ros2_ws/src/isac_beamformer', 'ros2_ws/src/uav_dynamics_sim', 'ros2_ws/src/isac_common'):
    sys.path.insert(0, str(ROOT / p))

import cvxpy as cp  # noqa: E402

from isac_beamformer import slot_solver as ss  # noqa: E402
from isac_beamformer.slot_solver.feasibility import _initial_point, _make_feasible, _max_min_ratio  # noqa: E402
from isac_beamformer.slot_solver.geometry import _clip_psd, _interference_point, _slot, _true_rate  # noqa: E402
from isac_beamformer.slot_solver.prop1 import _Point, _reconstruct  # noqa: E402
from isac_common.scenario import load_scenario  # noqa: E402


def obvious_slot(scn, pos, opts: ss.SolverOptions) -> tuple[float, int, list[float], float]:
    """SCA over (P2.5)^(k) the obvious way: rebuild the full complex cvxpy problem every iteration."""
    t0 = time.perf_counter()
    sl = _slot(scn, pos)
    M, N = sl.h.shape
    pos_j = sl.c > 0
    t_iso = float(np.min(1.0 / N / sl.c[pos_j]))
    S0 = np.eye(N) / N if t_iso >= 1 else _max_min_ratio(sl, opts)[1]
    pt = _initial_point(sl, S0, 1.0)
    hh = [np.outer(h, h.conj()) for h in sl.h]
    aa = [np.outer(a, a.conj()) for a in sl.a]
    R_prev, _ = _true_rate(sl, pt.Xs, pt.G)
    sdp_times = []
    it = 0
    for it in range(1, opts.max_iterations + 1):
        E = _interference_point(sl, pt.Xs, pt.G)
        W = [cp.Variable((N, N), hermitian=True) for _ in range(M)]
        G = cp.Variable((N, N), hermitian=True)
        S = sum(W) + G
        obj = 0
        for m in range(M):
            T = cp.real(cp.trace(hh[m] @ S))
            I = T - cp.real(cp.trace(hh[m] @ W[m]))
            obj = obj + sl.rho[m] * (cp.log(T / E[m] + 1.0 / E[m]) - (I + 1.0) / E[m])   # (28)
        cons = [w >> 0 for w in W] + [G >> 0, cp.real(cp.trace(S)) <= 1.0]
        cons += [cp.real(cp.trace(aa[j] @ S)) >= sl.c[j] for j in range(len(aa))]
        prob = cp.Problem(cp.Maximize(obj), cons)
        ts = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')
            prob.solve(solver=cp.CLARABEL)
        sdp_times.append(time.perf_counter() - ts)
        if prob.status not in ('optimal', 'optimal_inaccurate'):
            raise RuntimeError(f'obvious SDP failed: {prob.status}')
        Xs = np.array([w.value for w in W])
        V, Gt, _ = _reconstruct(sl, Xs, G.value, opts)
        V, Gt, _ = _make_feasible(sl, V, _clip_psd(Gt), opts)
        pt = _Point(V, Gt)
        R, _ = _true_rate(sl, pt.Xs, pt.G)
        if abs(R - R_prev) <= opts.rel_tol * abs(R):
            break
        R_prev = R
    return R, it, sdp_times, time.perf_counter() - t0


def _pct(v, q) -> float:
    return float(np.percentile(np.asarray(v, float), q))


def slot_comparison(scn, n_slots: int, thresholds, with_prev: bool = True, with_baseline: bool = False) -> None:
    """Cold slot-integrated solves vs the old single-point solve, same positions, same run."""
    rng = np.random.default_rng(1)
    K = 51
    t = np.linspace(0.0, 1.0, K)[:, None]
    starts = [np.array([450.0, 420.0]) + rng.uniform(0, 100, 2) * [1.0, 1.05] for _ in range(n_slots)]
    heads = [rng.uniform(0, 2 * np.pi) for _ in range(n_slots)]
    paths = [p0 + t * 15.0 * np.array([np.cos(a), np.sin(a)]) for p0, a in zip(starts, heads)]
    old = ss.SolverOptions(backend='cvxpy')
    new = ss.SolverOptions(backend='direct')
    # the slot solver before the beam-space pieces: SDP steps only from the all-sensing start
    prev_opts = ss.SolverOptions(backend='direct', polish=False, polish_first=False, guess_users=False,
                                 ws_seed='ends')
    # the slot solver before the sensing-constrained polish and the binding-point working-set seeds
    base_opts = ss.SolverOptions(backend='direct', polish_sensing=False, ws_bind_tol=0.0)
    ss.solve_slot(scn, paths[0][0], options=old)        # compile the cvxpy problems once
    ss.solve_slot(scn, paths[0], options=new)
    for th in thresholds:
        s2 = scn.with_threshold(th)
        base, slot, single_new, gain_old, prev, bl = [], [], [], [], [], []
        cpu = {'old': [], 'slot': [], 'single': [], 'prev': [], 'base': []}
        wall = {'slot': [], 'base': []}
        def run_base(p) -> None:
            c4, w4 = time.process_time(), time.perf_counter()
            bl.append(ss.solve_slot(s2, p, options=base_opts))
            cpu['base'].append(time.process_time() - c4)
            wall['base'].append(time.perf_counter() - w4)

        for i_slot, p in enumerate(paths):
            # the baseline runs before the slot solve on even slots, after it on odd ones (order effects)
            if with_baseline and i_slot % 2 == 0:
                run_base(p)
            c0 = time.process_time()
            r0 = ss.solve_slot(s2, p[0], options=old)
            c1, w1 = time.process_time(), time.perf_counter()
            base.append(r0.solve_time_s)
            r1 = ss.solve_slot(s2, p, options=new)
            c2 = time.process_time()
            wall['slot'].append(time.perf_counter() - w1)
            if with_baseline:
                if i_slot % 2:
                    run_base(p)
                bl[-1] = (bl[-1], r1)
            slot.append((r1.solve_time_s, r1.sca_iterations, r1.sdp_solves, r1.weighted_sum_rate, r1.min_gain_ratio,
                         r1.status, r1.prop1_max_rel_error, r1.history[-1] if r1.history else np.nan))
            r2 = ss.solve_slot(s2, p[0], options=new)
            c3 = time.process_time()
            single_new.append(r2.solve_time_s)
            cpu['old'].append(c1 - c0)
            cpu['slot'].append(c2 - c1)
            cpu['single'].append(c3 - c2)
            if with_prev:
                c4 = time.process_time()
                r3 = ss.solve_slot(s2, p, options=prev_opts)
                cpu['prev'].append(time.process_time() - c4)
                prev.append((r3.solve_time_s, r3.sdp_solves, r3.history[-1] if r3.history else np.nan,
                             r3.min_gain_ratio))
            # the old beams held over the same slot path: slot rate and worst gain ratio
            W = np.broadcast_to(r0.w, (K,) + r0.w.shape)
            G = np.broadcast_to(r0.gd, (K,) + r0.gd.shape)
            from isac_beamformer import channel
            rr = channel.weighted_sum_rate(p, W, G, s2)
            wt = np.ones(K)
            wt[0] = wt[-1] = 0.5
            gr = channel.beam_pattern_gains(p, W, G, s2) / s2.gain_thresholds_w[None, :]
            gain_old.append((float(rr @ wt / wt.sum()), float(gr.min())))
        ts = [x[0] for x in slot]
        print(f'slot-integrated vs old single-point, Theta_th = {th:g} W, {n_slots} cold slots (K = {K} points, 15 m)')
        print(f'  old single-point (cvxpy):  median {np.median(base):.3f} s, p95 {_pct(base, 95):.3f} s')
        print(f'  single-point (direct):     median {np.median(single_new):.3f} s, p95 {_pct(single_new, 95):.3f} s '
              f'(ratio to old {np.median(single_new) / np.median(base):.2f})')
        print(f'  slot-integrated (direct):  median {np.median(ts):.3f} s, p95 {_pct(ts, 95):.3f} s '
              f'(ratio to old: median {np.median(ts) / np.median(base):.2f}, p95 {_pct(ts, 95) / _pct(base, 95):.2f}); '
              f'SCA iterations median {np.median([x[1] for x in slot]):.0f}, SDPs median {np.median([x[2] for x in slot]):.0f}')
        print(f'  CPU seconds of this process (the machine is shared; wall time includes waiting): old median '
              f'{np.median(cpu["old"]):.3f}, single-point direct {np.median(cpu["single"]):.3f}, slot-integrated '
              f'{np.median(cpu["slot"]):.3f} (p95 {_pct(cpu["slot"], 95):.3f}; ratio to old '
              f'{np.median(cpu["slot"]) / np.median(cpu["old"]):.2f})')
        print(f'  slot rate: slot-integrated median {np.median([x[3] for x in slot]):.3f} vs old beams held '
              f'{np.median([g[0] for g in gain_old]):.3f} bit/s/Hz; worst gain ratio: slot-integrated '
              f'{min(x[4] for x in slot):.4f}, old beams {min(g[1] for g in gain_old):.4f}; '
              f'statuses {sorted(set(x[5] for x in slot))}; rank-one loss max {max(x[6] for x in slot):.2e}')
        if prev:
            tp = [x[0] for x in prev]
            dobj = [(a[7] - b[2]) / abs(b[2]) for a, b in zip(slot, prev)]
            print(f'  slot-integrated, SDP steps only (before the beam-space first step, polish, user guess, far-point '
                  f'seeds): median {np.median(tp):.3f} s, p95 {_pct(tp, 95):.3f} s, SDPs median '
                  f'{np.median([x[1] for x in prev]):.0f}; CPU median {np.median(cpu["prev"]):.3f} s '
                  f'(now / then: {np.median(cpu["slot"]) / np.median(cpu["prev"]):.2f}); slot objective now vs then '
                  f'(different SCA paths, stationary points of the same problem): median {np.median(dobj):+.2e}, '
                  f'min {min(dobj):+.2e}, max {max(dobj):+.2e}; worst gain ratio then {min(x[3] for x in prev):.4f}')
        if bl:
            cb, cn, wb, wn = cpu['base'], cpu['slot'], wall['base'], wall['slot']
            dR = [(b[1].weighted_sum_rate - b[0].weighted_sum_rate) / b[0].weighted_sum_rate for b in bl]
            dO = [(b[1].history[-1] - b[0].history[-1]) / abs(b[0].history[-1]) for b in bl
                  if b[0].history and b[1].history]
            print(f'  baseline (slot solver without the sensing-constrained polish and binding-point seeds), same '
                  f'slots, same run: CPU median {np.median(cb):.3f} s, p95 {_pct(cb, 95):.3f} s, max {max(cb):.3f} s '
                  f'-> now {np.median(cn):.3f} / {_pct(cn, 95):.3f} / {max(cn):.3f} s (ratios {np.median(cn) / np.median(cb):.2f}'
                  f' / {_pct(cn, 95) / _pct(cb, 95):.2f}); wall median {np.median(wb):.3f}, p95 {_pct(wb, 95):.3f} s -> '
                  f'{np.median(wn):.3f} / {_pct(wn, 95):.3f} s; conic solves per slot {[b[0].sdp_solves for b in bl]} -> '
                  f'{[b[1].sdp_solves for b in bl]}')
            print(f'  rate now vs baseline, relative: slot-average (K points) min {min(dR):+.2e}, max {max(dR):+.2e}, '
                  f'max |.| {max(abs(x) for x in dR):.2e}; objective ({ss.SolverOptions().objective_points} points) '
                  f'min {min(dO):+.2e}, max {max(dO):+.2e}; worst gain ratio baseline '
                  f'{min(b[0].min_gain_ratio for b in bl):.5f}, now {min(b[1].min_gain_ratio for b in bl):.5f}; '
                  f'statuses now {sorted(set(b[1].status for b in bl))}')
        print(f'  load average during this threshold (2 cores): {os.getloadavg()[0]:.1f}')


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--positions', type=int, default=12, help='positions for the fast solver')
    ap.add_argument('--obvious-positions', type=int, default=3, help='positions for the obvious one')
    ap.add_argument('--no-schedule', action='store_true')
    ap.add_argument('--slots', type=int, default=8, help='slot paths for the slot-integrated comparison (0: skip)')
    ap.add_argument('--theta-th', type=float, nargs='+', default=[1e-7, 1e-5], help='thresholds [W] for it')
    ap.add_argument('--only-slots', action='store_true', help='run the slot-integrated comparison only')
    ap.add_argument('--no-prev', action='store_true', help='skip the slot solver with SDP steps only')
    ap.add_argument('--baseline', action='store_true',
                    help='also run the slot solver without the sensing-constrained polish (polish_sensing) and the '
                         'binding-point working-set seeds (ws_bind_tol) on the same slots: CPU, wall, rate differences')
    args = ap.parse_args()
    if args.slots > 0:
        slot_comparison(load_scenario('paper'), args.slots, args.theta_th, with_prev=not args.no_prev,
                        with_baseline=args.baseline)
    if args.only_slots:
        return
    scn = load_scenario('paper')
    opts = ss.SolverOptions()
    rng = np.random.default_rng(0)
    fixed = [np.array(p) for p in ((450.0, 525.0), (500.0, 420.0), (550.0, 525.0))]
    extra = [np.array([450.0, 420.0]) + rng.uniform(0, 100, 2) * [1.0, 1.05] for _ in range(max(0, args.positions - 3))]
    positions = fixed + extra

    ss.solve_slot(scn, fixed[0])    # compile the cached cvxpy problems (once per process)
    fast = []
    for p in positions:
        r = ss.solve_slot(scn, p, options=opts)
        fast.append(r)
    per_sdp = [r.sdp_time_s / max(r.sdp_solves, 1) for r in fast]
    print(f'fast solver ({len(fast)} positions, cold start, single process)')
    print(f'  per converged slot: median {np.median([r.solve_time_s for r in fast]):.3f} s '
          f'(min {min(r.solve_time_s for r in fast):.3f}, max {max(r.solve_time_s for r in fast):.3f})')
    print(f'  per SDP:            median {np.median(per_sdp) * 1e3:.1f} ms; SCA iterations median '
          f'{np.median([r.sca_iterations for r in fast]):.0f}, SDPs per slot median {np.median([r.sdp_solves for r in fast]):.0f}')
    print(f'  time in conic solves: {sum(r.sdp_time_s for r in fast) / sum(r.solve_time_s for r in fast) * 100:.0f} %')
    bad = [r for r in fast if r.status != 'optimal']
    print(f'  statuses: {len(fast) - len(bad)} optimal, {len(bad)} other')

    print(f'obvious implementation ({args.obvious_positions} positions: full complex SDP rebuilt each iteration, Clarabel)')
    rows = []
    for p, r in zip(positions[:args.obvious_positions], fast):
        R, it, sdp_t, tot = obvious_slot(scn, p, opts)
        rows.append((R, it, sdp_t, tot))
        print(f'  ({p[0]:.1f}, {p[1]:.1f}): obvious R = {R:.6f} in {it} it, {tot:.2f} s '
              f'(median SDP incl. build {np.median(sdp_t):.2f} s) | fast R = {r.weighted_sum_rate:.6f} '
              f'in {r.sca_iterations} it, {r.solve_time_s:.3f} s | rel diff {(r.weighted_sum_rate - R) / R:+.2e}')
    if rows:
        ob_slot = np.median([x[3] for x in rows])
        ob_sdp = np.median([t for x in rows for t in x[2]])
        fs = np.median([r.solve_time_s for r in fast[:len(rows)]])
        print(f'  obvious per converged slot median {ob_slot:.2f} s, per SDP {ob_sdp:.2f} s; '
              f'speed-up per slot on the same positions {ob_slot / fs:.1f}x')

    if not args.no_schedule:
        t = np.linspace(0.0, 1.0, scn.num_slots)
        path = np.stack([450 + 100 * t, 525 - 110 * np.sin(np.pi * t)], axis=1)
        t0 = time.perf_counter()
        sched = ss.solve_schedule(scn, path, workers=2)
        dt = time.perf_counter() - t0
        print(f'schedule: {len(sched)} slots on 2 workers in {dt:.2f} s (warm starts chained in chunks); '
              f'median slot {np.median([r.solve_time_s for r in sched]):.3f} s, '
              f'mean SCA iterations {np.mean([r.sca_iterations for r in sched]):.1f}, '
              f'{sum(r.ok for r in sched)} optimal')


if __name__ == '__main__':
    main()
