#!/usr/bin/env python3
"""Planner benchmark: wall time per phase (initial fit, beamforming, trajectory) and total, and the
planned R_ave, for P0, P1 and P2 on a scenario (default: the paper's, 60 slots, 30 s).

Usage (repo root):
  PYTHONPATH=ros2_ws/src/isac_common:ros2_ws/src/uav_dynamics_sim:ros2_ws/src/isac_beamformer:ros2_ws/src/isac_planner \
      .venv/bin/python bench/bench_planner.py [--scenario paper] [--schemes P0 P1 P2] [--max-outer 6] \
      [--compare-ref COMMIT]
``--compare-ref COMMIT`` also plans each scheme with that commit's whole stack (its ros2_ws/src
python packages, exported with ``git archive``, first on sys.path of a subprocess: isac_common,
isac_beamformer, isac_planner and what they import, not today's beamformer under an old planner),
right after the current one, and prints the wall-time ratio reference / this (the speed-up): on a
loaded machine only the ratio means something.  ``--profile`` prints, per outer iteration, the
beamforming call: slots solved / skipped, conic solves, polishes and SCA iterations per slot, the
workers' solve seconds, pool start-up and the pickled job size, and how far each slot's path moved
since the previous call (the reference is profiled the same way where its beamformer allows).
``--threshold-dbm`` plans at another Theta_th.  Prints figures; it is not a timed test.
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
_REF_MODE = '--ref-worker' in sys.argv      # the subprocess of --compare-ref: its own stack is on sys.path
if not _REF_MODE:
    for _pkg in ('isac_common', 'uav_dynamics_sim', 'isac_beamformer', 'isac_planner'):
        _p = os.path.join(_ROOT, 'ros2_ws', 'src', _pkg)
        if _p not in sys.path:
            sys.path.insert(0, _p)

import numpy as np  # noqa: E402

if not _REF_MODE:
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


def profiled(beamform, log: list):
    """``beamform`` wrapped to record each call: wall, slots solved / skipped, conic solves, polishes,
    SCA iterations, the workers' solve seconds, and how far each slot's path moved since the
    previous call (only SlotResult fields that old commits have too; pool figures where the
    beamformer keeps ``stats``)."""
    prev: list = []

    def wrapped(positions, warm_starts=None):
        pos = np.asarray(positions, dtype=float)
        t0 = time.perf_counter()
        out = beamform(positions, warm_starts)
        wall = time.perf_counter() - t0
        g = lambda name, d=0: [getattr(r, name, d) for r in out]   # noqa: E731
        move = (np.max(np.linalg.norm(pos.reshape(len(pos), -1, 2) - prev[-1].reshape(len(pos), -1, 2), axis=2), axis=1)
                if prev and prev[-1].shape == pos.shape else None)
        prev.append(pos)
        rec = dict(call=len(log) + 1, wall_s=wall, slots=len(out), skipped=int(sum(g('skipped', False))),
                   sdp_solves=int(sum(g('sdp_solves'))), polish_steps=int(sum(g('polish_steps'))),
                   sca_iterations=int(sum(g('sca_iterations'))), solve_s=float(sum(g('solve_time_s', 0.0))),
                   solve_s_max=float(max(g('solve_time_s', 0.0))), capped=sum('cap' in str(m) for m in g('message', '')),
                   move_m=None if move is None else dict(median=float(np.median(move)), p90=float(np.quantile(move, 0.9)),
                                                         max=float(np.max(move)),
                                                         below_0p1=int(np.sum(move <= 0.1)),
                                                         below_0p5=int(np.sum(move <= 0.5))))
        st = getattr(beamform, 'stats', None)
        if st:
            rec.update(pool_started=st[-1].get('pool_started'), job_bytes=st[-1].get('job_bytes'))
        log.append(rec)
        return out

    return wrapped


def print_profile(tag: str, log: list) -> None:
    for r in log:
        solved = r['slots'] - r['skipped']
        mv = r['move_m']
        mv_s = (f"; path moved median {mv['median']:.3g} m, p90 {mv['p90']:.3g}, max {mv['max']:.3g} "
                f"(<= 0.1 m: {mv['below_0p1']}, <= 0.5 m: {mv['below_0p5']} slots)") if mv else ''
        pool = '' if r.get('pool_started') is None else f", pool {'started' if r['pool_started'] else 'reused'}"
        jb = '' if not r.get('job_bytes') else f", jobs {r['job_bytes'] / 1e3:.0f} kB pickled"
        print(f"    [{tag}] call {r['call']}: wall {r['wall_s']:.1f} s, solved {solved}/{r['slots']} "
              f"(skipped {r['skipped']}, SCA cap hit {r['capped']}), conic {r['sdp_solves']} "
              f"({r['sdp_solves'] / max(solved, 1):.1f}/slot), polish {r['polish_steps']}, "
              f"SCA it {r['sca_iterations']}, workers' solve {r['solve_s']:.1f} s (slowest slot "
              f"{r['solve_s_max']:.2f} s){pool}{jb}{mv_s}", flush=True)


def export_stack(commit: str) -> list:
    """``commit``'s ros2_ws/src python packages (git archive into a temporary directory): the
    directories to put first on sys.path (every package directory holding its python package)."""
    data = subprocess.run(['git', '-C', _ROOT, 'archive', commit, 'ros2_ws/src'], check=True,
                          capture_output=True).stdout
    tmp = tempfile.mkdtemp(prefix='stack_ref_')
    with tarfile.open(fileobj=io.BytesIO(data)) as tf:
        tf.extractall(tmp, filter='data')
    src = os.path.join(tmp, 'ros2_ws', 'src')
    paths = [os.path.join(src, d) for d in sorted(os.listdir(src))
             if os.path.isfile(os.path.join(src, d, d, '__init__.py'))]
    # plugin entry points (e.g. the schemes, 'isac.schemes') live in installed metadata: write the
    # reference's own, from its setup.py files, so that it never sees this checkout's plugins
    import ast
    meta = os.path.join(tmp, 'meta')
    for d in paths:
        setup = os.path.join(d, 'setup.py')
        if not os.path.isfile(setup):
            continue
        groups: dict = {}
        for node in ast.walk(ast.parse(open(setup).read())):
            if isinstance(node, ast.Dict):
                for k, v in zip(node.keys, node.values):
                    if (isinstance(k, ast.Constant) and isinstance(k.value, str) and k.value != 'console_scripts'
                            and isinstance(v, ast.List) and all(isinstance(e, ast.Constant) for e in v.elts)):
                        groups[k.value] = [e.value for e in v.elts]
        if groups:
            name = os.path.basename(d)
            info = os.path.join(meta, f'{name}_ref-0.dist-info')
            os.makedirs(info, exist_ok=True)
            with open(os.path.join(info, 'METADATA'), 'w') as fh:
                fh.write(f'Metadata-Version: 2.1\nName: {name}-ref\nVersion: 0\n')
            with open(os.path.join(info, 'entry_points.txt'), 'w') as fh:
                for g, eps in groups.items():
                    fh.write(f'[{g}]\n' + ''.join(f'{e}\n' for e in eps) + '\n')
    return paths + ([meta] if os.path.isdir(meta) else [])


def reference_run(commit: str, paths: list, scenario: str, scheme: str, a) -> dict:
    """Plan ``scheme`` with ``commit``'s stack in a subprocess; its figures (JSON on the last line)."""
    env = dict(os.environ)
    here = os.path.join(_ROOT, 'ros2_ws')
    keep = [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p and not p.startswith(here)]
    env['PYTHONPATH'] = os.pathsep.join(paths + keep)
    cmd = [sys.executable, os.path.abspath(__file__), '--ref-worker', '--scenario', scenario, '--schemes', scheme,
           '--max-outer', str(a.max_outer), '--sqp-maxiter', str(a.sqp_maxiter),
           '--penalty-rounds', str(a.penalty_rounds)] + (['--threshold-dbm', str(a.threshold_dbm)]
                                                        if a.threshold_dbm is not None else []) \
        + (['--profile'] if a.profile else [])
    p = subprocess.run(cmd, env=env, cwd=tempfile.gettempdir(), capture_output=True, text=True)
    lines = p.stdout.strip().splitlines()
    if p.returncode != 0 or not lines or not lines[-1].startswith('{'):
        raise RuntimeError(f'reference {commit} failed (exit {p.returncode}): {p.stderr.strip().splitlines()[-3:]}')
    return json.loads(lines[-1])


def ref_worker(a) -> int:
    """--ref-worker: plan with whatever stack is first on sys.path (the reference's); JSON figures."""
    import importlib
    planner = importlib.import_module('isac_planner.planner')
    pkg = importlib.import_module('isac_planner')
    for mod in ('isac_planner', 'isac_beamformer', 'isac_common'):
        m = sys.modules.get(mod)
        if m is not None and _ROOT in os.path.abspath(getattr(m, '__file__', '') or ''):
            raise RuntimeError(f'{mod} imported from this checkout, not the reference: {m.__file__}')
    scn = planner.load_scenario(a.scenario)
    if a.threshold_dbm is not None:
        scn = scn.with_threshold(1e-3 * 10 ** (a.threshold_dbm / 10))
    opts = pkg.PlannerOptions(max_outer_iterations=a.max_outer, sqp_maxiter=a.sqp_maxiter,
                              penalty=pkg.PenaltyOptions(max_penalty_rounds=a.penalty_rounds))
    try:     # compile the channel kernels outside the timed plan, as the parent's channel timing does
        global channel, SlotChannel, steps_per_slot
        from isac_beamformer import channel
        from isac_planner.fast_channel import SlotChannel
        steps_per_slot = planner.steps_per_slot
        channel_eval_timing(scn, repeats=1)
    except (ImportError, AttributeError):
        pass
    log: list = []
    bf = None
    if a.profile:
        try:
            from isac_planner.beams import library_beamformer
            bf = profiled(library_beamformer(scn, opts.beamform_workers, gain_margin=opts.gain_margin), log)
        except (ImportError, TypeError, AttributeError):
            bf = None
    t0 = time.perf_counter()
    res = planner.plan(scn, a.schemes[0], opts, beamform=bf)
    wall = time.perf_counter() - t0
    print(json.dumps(dict(wall_s=wall, avg_rate=float(res.avg_rate), success=bool(res.success), nit=int(res.nit),
                          message=str(res.message), history=[float(h) for h in res.avg_rate_history],
                          beamforming_s=float(res.timings.get('beamforming_s', float('nan'))),
                          trajectory_s=float(res.timings.get('trajectory_s', float('nan'))),
                          init_s=float(res.timings.get('init_s', float('nan'))), profile=log,
                          files=planner.__file__)))
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='paper')
    if _REF_MODE:       # the parent passes every value
        ap.add_argument('--schemes', nargs='+')
        for opt in ('--max-outer', '--sqp-maxiter', '--penalty-rounds'):
            ap.add_argument(opt, type=int)
    else:
        ap.add_argument('--schemes', nargs='+', default=list(schemes.names()), choices=schemes.names())
        ap.add_argument('--max-outer', type=int, default=PlannerOptions().max_outer_iterations)
        ap.add_argument('--sqp-maxiter', type=int, default=PlannerOptions().sqp_maxiter)
        ap.add_argument('--penalty-rounds', type=int, default=PenaltyOptions().max_penalty_rounds)
    ap.add_argument('--json', default='', help='also write the figures to this JSON file')
    ap.add_argument('--verbose', action='store_true', help='print every outer-iteration progress report')
    ap.add_argument('--compare-ref', default='', metavar='COMMIT',
                    help="also plan with this commit's whole stack (subprocess) and print the ratio")
    ap.add_argument('--profile', action='store_true', help='print each beamforming call (see above)')
    ap.add_argument('--threshold-dbm', type=float, default=None, help='Theta_th of every target [dBm]')
    ap.add_argument('--ref-worker', action='store_true', help=argparse.SUPPRESS)
    if not _REF_MODE:
        ap.add_argument('--beam-skip-m', type=float, default=PlannerOptions().beam_skip_move_m,
                        help='PlannerOptions.beam_skip_move_m (this code only; issue 25 measured 0.02)')
        ap.add_argument('--beam-polish-m', type=float, default=PlannerOptions().beam_warm_polish_move_m,
                        help='PlannerOptions.beam_warm_polish_move_m (this code only; issue 25 measured 2.0)')
    a = ap.parse_args()
    if a.ref_worker:
        return ref_worker(a)
    scn = load_scenario(a.scenario)
    if a.threshold_dbm is not None:
        scn = scn.with_threshold(1e-3 * 10 ** (a.threshold_dbm / 10))
    opts = PlannerOptions(max_outer_iterations=a.max_outer, sqp_maxiter=a.sqp_maxiter,
                          penalty=PenaltyOptions(max_penalty_rounds=a.penalty_rounds),
                          beam_skip_move_m=a.beam_skip_m, beam_warm_polish_move_m=a.beam_polish_m)
    ref_paths = export_stack(a.compare_ref) if a.compare_ref else []
    print(f'load average {open("/proc/loadavg").read().split()[:3]}', flush=True)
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
        log: list = []
        bf = None
        if a.profile:
            from isac_planner.beams import library_beamformer
            bf = profiled(library_beamformer(scn, opts.beamform_workers, gain_margin=opts.gain_margin,
                                             skip_move_m=opts.beam_skip_move_m,
                                        warm_polish_move_m=opts.beam_warm_polish_move_m), log)
        t0 = time.perf_counter()
        res = plan(scn, scheme, opts, beamform=bf, on_progress=cb)
        wall = time.perf_counter() - t0
        if log:
            print_profile('this', log)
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
            load0 = open('/proc/loadavg').read().split()[0]
            rr = reference_run(a.compare_ref, ref_paths, a.scenario, scheme, a)
            load1 = open('/proc/loadavg').read().split()[0]
            rwall = rr['wall_s']
            row.update(ref_commit=a.compare_ref, ref_wall_s=rwall, ref_avg_rate=rr['avg_rate'], ref_success=rr['success'],
                       ref_message=rr['message'], ref_profile=rr['profile'], speedup=rwall / wall,
                       rel_rate=(res.avg_rate - rr['avg_rate']) / abs(rr['avg_rate']))
            if rr['profile']:
                print_profile(a.compare_ref, rr['profile'])
            print(f"    reference {a.compare_ref} (whole stack, {rr['files']}): total {rwall:.1f} s (init "
                  f"{rr['init_s']:.1f}, beamforming {rr['beamforming_s']:.1f}, trajectory {rr['trajectory_s']:.1f} s; "
                  f"R_ave {rr['avg_rate']:.5f}, outer {rr['nit']}, success {rr['success']}, history "
                  f"{[round(h, 5) for h in rr['history']]}); load {load0} -> {load1}\n"
                  f"    {scheme} speed-up reference / this = {rwall / wall:.2f}x, R_ave (this - ref) / ref = "
                  f"{row['rel_rate']:+.2e}", flush=True)
        rows.append(row)
        print(f'{scheme}: R_ave {res.avg_rate:.5f} bit/s/Hz  outer {res.nit}  status {res.status} '
              f'(load {open("/proc/loadavg").read().split()[0]}) '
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
