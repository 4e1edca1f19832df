#!/usr/bin/env python3
"""Benchmark of uav_dynamics_sim: tracking speed and the planner's RK4 hot loop.

Run from the repository root:
    PYTHONPATH=ros2_ws/src/isac_common:ros2_ws/src/uav_dynamics_sim .venv/bin/python bench/bench_dynamics.py [--json]

Reports
1. simulated seconds per wall second of the 30 s mission flown by the plant (saturated rotors, RK4
   physics at 1 kHz, cascaded PID at 100 Hz), PID-only and with feed-forward, against physics at
   the planner's 100 Hz and the numpy plant;
2. RK4 rollout of the 6-DoF model over 60 slots x 50 steps: numba vs pure numpy, same process;
3. rollout_with_sensitivities (per-step exact A_k, B_k) for the same horizon.

``--plan SCENARIO`` (needs the whole workspace; minutes of planning) instead plans P2 with
``isac_planner.planner.plan`` and flies it on the plant offline: actual-vs-planned error, time in
rotor saturation, maximum tilt, and the plan's controls integrated open loop at 1 ms against the
plan's own states.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _pkg in ('isac_common', 'uav_dynamics_sim'):
    _p = os.path.join(_ROOT, 'ros2_ws', 'src', _pkg)
    if _p not in sys.path:
        sys.path.insert(0, _p)

from uav_dynamics_sim import integrate  # noqa: E402
from uav_dynamics_sim.models import SixDofModel  # noqa: E402
from uav_dynamics_sim.plant import simulate_tracking  # noqa: E402
from uav_dynamics_sim.reference import plan_from_profile  # noqa: E402
from uav_dynamics_sim.trajectories import circle_reference  # noqa: E402
from isac_common.vehicle import VehicleParams  # noqa: E402

P2_X0 = np.array([450.0, 525.0, -1.0, -15.0, 0.67638, -0.001, -0.26295, 0.0, 0.0, 0.0])


def best_of(fn, repeat: int) -> float:
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def doublets(rng, n_slots, amp=(1500.0, 1500.0, 1.5e4)):
    a = rng.uniform(-1, 1, (n_slots // 4, 3)) * np.asarray(amp)
    return np.stack([a, -a, -a, a], axis=1).reshape(-1, 3)


def plant_fidelity(scenario: str) -> dict:
    """Plan P2 on ``scenario`` and fly it on the plant (see the module docstring)."""
    for pkg in ('isac_beamformer', 'isac_planner'):
        p = os.path.join(_ROOT, 'ros2_ws', 'src', pkg)
        if p not in sys.path:
            sys.path.insert(0, p)
    from isac_common.scenario import load_scenario
    from isac_planner.planner import plan
    scn = load_scenario(scenario)
    params = scn.vehicle_params()
    t0 = time.perf_counter()
    res = plan(scn, 'P2')
    out = {'scenario': scenario, 'planning_s': time.perf_counter() - t0, 'plan_success': bool(res.success),
           'plan_message': res.message}
    U = np.asarray(res.controls).reshape(-1, 3)
    st = np.asarray(res.slot_times)
    x0 = np.asarray(res.initial_state)
    ff, ref = plan_from_profile(st, U, x0, params, integration_step_s=params.integration_step_s)
    log = simulate_tracking(x0, float(st[-1] - st[0]), ref, params=params, feedforward=ff)
    Ts = float(st[1] - st[0])
    fine = integrate.rollout(SixDofModel(params), x0, U, Ts, int(round(Ts / 0.001)))
    k = int(round(params.integration_step_s / 0.001))
    out.update(actual_vs_planned_max_m=float(log.position_error.max()),
               actual_vs_planned_rms_m=log.rms_position_error, saturation_time_s=log.saturation_time_s,
               max_tilt_deg=float(np.degrees(np.abs(log.x[:, 4:6]).max())),
               open_loop_1ms_vs_plan_max_m=float(np.hypot(*(fine.x[::k, :2] - ref.data[:, :2]).T).max()))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--repeat', type=int, default=5, help='timing repetitions (best is reported)')
    ap.add_argument('--json', action='store_true', help='also print the figures as one JSON line')
    ap.add_argument('--plan', metavar='SCENARIO', help='plan P2 on SCENARIO and fly it on the plant')
    args = ap.parse_args(argv)
    if args.plan:
        res = plant_fidelity(args.plan)
        for k, v in res.items():
            print(f'{k:32s} {v}')
        if args.json:
            print(json.dumps(res))
        return 0

    params = VehicleParams()
    model = SixDofModel(params)
    P, K, T_slot = 60, 50, 0.5
    horizon = P * T_slot
    rng = np.random.default_rng(0)
    U = doublets(rng, P)
    res = {'numba_available': integrate.NUMBA_AVAILABLE}

    # JIT: compile or load the on-disk cache (first call in a fresh process)
    t0 = time.perf_counter()
    integrate.rollout(model, P2_X0, U[:1], T_slot, 1)
    integrate.rollout_with_sensitivities(model, P2_X0, U[:1], T_slot, 1)
    res['jit_warmup_s'] = time.perf_counter() - t0

    # 1. tracking, 30 s mission at 100 Hz
    ref = circle_reference(150.0, 20.0, horizon, params=params)
    x0 = ref.state6(0.0)
    simulate_tracking(x0, 0.5, ref, params=params)   # warm-up
    t_pid = best_of(lambda: simulate_tracking(x0, horizon, ref, params=params), args.repeat)
    ff, plan = plan_from_profile(np.arange(P + 1) * T_slot, U, P2_X0, params)
    t_ff = best_of(lambda: simulate_tracking(P2_X0, horizon, plan, params=params, feedforward=ff), args.repeat)
    t_100 = best_of(lambda: simulate_tracking(x0, horizon, ref, params=params, physics_rate_hz=100.0), args.repeat)
    # numpy reference plant: 3 s of the mission (its per-second cost is flat), scaled to 30 s
    t_np = best_of(lambda: simulate_tracking(x0, 3.0, ref, params=params, backend='numpy'), 1) * horizon / 3.0
    res['tracking_realtime_factor_pid'] = horizon / t_pid
    res['tracking_realtime_factor_feedforward'] = horizon / t_ff
    res['tracking_realtime_factor_pid_100hz_physics'] = horizon / t_100
    res['tracking_realtime_factor_pid_numpy_plant'] = horizon / t_np
    print(f'tracking, 30 s mission, 100 Hz control, saturated plant, RK4 physics at 1 kHz (30000 steps):')
    print(f'  PID only            {t_pid * 1e3:8.1f} ms  -> {horizon / t_pid:7.0f}x real time (target >= 200x)')
    print(f'  with feed-forward   {t_ff * 1e3:8.1f} ms  -> {horizon / t_ff:7.0f}x real time')
    print(f'  physics at 100 Hz   {t_100 * 1e3:8.1f} ms  -> {horizon / t_100:7.0f}x real time '
          f'(1 kHz costs {t_pid / t_100:.2f}x)')
    print(f'  numpy plant (ref.)  {t_np * 1e3:8.1f} ms  -> {horizon / t_np:7.0f}x real time '
          f'(numba {t_np / t_pid:.0f}x faster)')

    # 2. rollout 60 slots x 50 steps
    t_nb = best_of(lambda: integrate.rollout(model, P2_X0, U, T_slot, K, backend='numba'), args.repeat)
    t_npr = best_of(lambda: integrate.rollout(model, P2_X0, U, T_slot, K, backend='numpy'), max(1, args.repeat // 2))
    res['rollout_numba_ms'] = t_nb * 1e3
    res['rollout_numpy_ms'] = t_npr * 1e3
    res['rollout_speedup'] = t_npr / t_nb
    print(f'RK4 rollout, 6-DoF, {P} slots x {K} steps ({P * K} steps):')
    print(f'  numba {t_nb * 1e3:8.2f} ms   numpy {t_npr * 1e3:8.1f} ms   ratio {t_npr / t_nb:6.0f}x')

    # 3. rollout with exact discrete sensitivities
    t_snb = best_of(lambda: integrate.rollout_with_sensitivities(model, P2_X0, U, T_slot, K, backend='numba'),
                    args.repeat)
    t_snp = best_of(lambda: integrate.rollout_with_sensitivities(model, P2_X0, U, T_slot, K, backend='numpy'), 1)
    res['sens_numba_ms'] = t_snb * 1e3
    res['sens_numpy_ms'] = t_snp * 1e3
    res['sens_speedup'] = t_snp / t_snb
    print(f'rollout_with_sensitivities (A_k 10x10, B_k 10x3 per step), {P * K} steps:')
    print(f'  numba {t_snb * 1e3:8.2f} ms   numpy {t_snp * 1e3:8.1f} ms   ratio {t_snp / t_snb:6.0f}x')
    print(f'JIT warm-up (compile or cache load): {res["jit_warmup_s"]:.2f} s')
    if args.json:
        print(json.dumps(res))
    return 0


if __name__ == '__main__':
    sys.exit(main())
