"""`isac beamform --x X --y Y [--scenario FILE] [--json]`: the beams of one slot at one position."""
from __future__ import annotations

import json
import math
import sys

import numpy as np

from isac_common.cliargs import RUNTIME_ERROR, USAGE_ERROR, ArgumentParser, fail
from isac_common.units import dbm_to_w, ratio_db, w_to_dbm


def result_to_json(res, scn, x: float, y: float) -> dict:
    """The slot as JSON, with SlotBeamforming's field names and layouts (watt units)."""
    w = np.asarray(res.w, dtype=complex)
    gd = np.asarray(res.gd, dtype=complex)
    return {
        'uav_position': {'x': x, 'y': y, 'z': scn.altitude},
        'num_antennas': scn.num_antennas, 'num_users': scn.num_users,
        'status': res.status, 'message': res.message,
        'weighted_sum_rate': float(res.weighted_sum_rate),
        'user_rates': [float(v) for v in res.user_rates],
        'target_gains_w': [float(v) for v in res.target_gains_w],
        'thresholds': [float(v) for v in scn.gain_thresholds_w],
        'power_w': float(res.power_w), 'p_max_w': scn.p_max_w,
        'sca_iterations': int(res.sca_iterations), 'solve_time_s': float(res.solve_time_s),
        'min_gain_ratio': float(getattr(res, 'min_gain_ratio', float('nan'))),
        'min_gain_margin_db': float(np.min(ratio_db(np.asarray(res.target_gains_w), scn.gain_thresholds_w))),
        'w_real': w.real.ravel().tolist(), 'w_imag': w.imag.ravel().tolist(),
        'gd_real': gd.real.ravel().tolist(), 'gd_imag': gd.imag.ravel().tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = ArgumentParser(prog='isac beamform', description=__doc__ + (
        '\nUsers and targets are numbered from 0; gains are printed in dBm, margins in dB.\n'
        'Exit codes: 0 optimal, 1 the solver did not reach an optimal slot, 2 bad input.'))
    ap.add_argument('--x', type=float, required=True, help='UAV x [m] (required)')
    ap.add_argument('--y', type=float, required=True, help='UAV y [m] (required)')
    ap.add_argument('--scenario', default='paper', help='shipped name (paper, quick) or YAML path')
    ap.add_argument('--theta-th-dbm', type=float, default=None,
                    help='gain threshold of every target [dBm] (default: the scenario\'s)')
    ap.add_argument('--json', action='store_true', help='print the slot as JSON')
    ap.add_argument('--verbose', action='store_true', help='also print the solver\'s internal notes')
    args = ap.parse_args(argv)
    from isac_beamformer import slot_solver
    from isac_common.scenario import ScenarioError, load_scenario
    if not (math.isfinite(args.x) and math.isfinite(args.y)):
        return fail('isac beamform', '--x and --y must be finite numbers', USAGE_ERROR)
    try:
        scn = load_scenario(args.scenario)
        if args.theta_th_dbm is not None:
            scn = scn.with_threshold(dbm_to_w(args.theta_th_dbm))
    except (ScenarioError, OSError) as exc:
        return fail('isac beamform', str(exc), USAGE_ERROR)
    res = slot_solver.solve_slot(scn, np.array([args.x, args.y]))
    if args.json:
        print(json.dumps(result_to_json(res, scn, args.x, args.y), indent=2))
    else:
        notes = [n for n in (res.message or '').split('; ')
                 if n and (args.verbose or not n.startswith('KKT'))]
        print(f'position ({args.x:.1f}, {args.y:.1f}, {scn.altitude:.1f}) m, scenario {scn.name}')
        print(f'status {res.status}{": " + "; ".join(notes) if notes else ""}')
        print(f'weighted sum rate {res.weighted_sum_rate:.4f} bits/s/Hz  '
              f'({res.sca_iterations} SCA iterations, {res.solve_time_s:.2f} s)')
        print('user rates [bits/s/Hz] ' + '  '.join(f'{k}: {r:.3f}' for k, r in enumerate(res.user_rates)))
        print(f'power {res.power_w:.4f} W of {scn.p_max_w} W')
        margin = ratio_db(np.asarray(res.target_gains_w), scn.gain_thresholds_w)
        j = int(np.argmin(margin))
        print(f'min gain margin {margin[j]:+.2f} dB (target {j}: {w_to_dbm(res.target_gains_w[j]):.2f} dBm vs '
              f'threshold {w_to_dbm(scn.gain_thresholds_w[j]):.2f} dBm)')
    if res.status != 'optimal':
        return fail('isac beamform', f'solver status {res.status}: {res.message}', RUNTIME_ERROR)
    return 0


if __name__ == '__main__':
    sys.exit(main())
