"""`isac beamform --x X --y Y [--scenario FILE] [--json]`: the beams of one slot at one position."""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from isac_common.units import dbm_to_w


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
        'w_real': w.real.ravel().tolist(), 'w_imag': w.imag.ravel().tolist(),
        'gd_real': gd.real.ravel().tolist(), 'gd_imag': gd.imag.ravel().tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog='isac beamform', description=__doc__)
    ap.add_argument('--x', type=float, required=True, help='UAV x [m]')
    ap.add_argument('--y', type=float, required=True, help='UAV y [m]')
    ap.add_argument('--scenario', default='paper', help='shipped name (paper, quick) or YAML path')
    ap.add_argument('--theta-th-dbm', type=float, default=None,
                    help='override the gain threshold of every target [dBm]')
    ap.add_argument('--json', action='store_true', help='print the slot as JSON')
    args = ap.parse_args(argv)
    from isac_common.errors import InputError
    from isac_common.scenario import load_scenario
    if not (math.isfinite(args.x) and math.isfinite(args.y)):
        print('isac beamform: error: --x and --y must be finite numbers', file=sys.stderr)
        return 2
    try:   # before the solver's heavy imports: a bad file is refused at once
        scn = load_scenario(args.scenario)
        if args.theta_th_dbm is not None:
            scn = scn.with_threshold(dbm_to_w(args.theta_th_dbm))
    except InputError as exc:
        print(f'isac beamform: error: {exc}', file=sys.stderr)
        return 2
    from isac_beamformer import slot_solver
    res = slot_solver.solve_slot(scn, np.array([args.x, args.y]))
    if args.json:
        print(json.dumps(result_to_json(res, scn, args.x, args.y), indent=2))
    else:
        print(f'position ({args.x:.1f}, {args.y:.1f}, {scn.altitude:.1f}) m, scenario {scn.name}')
        print(f'status {res.status}{": " + res.message if res.message else ""}')
        print(f'weighted sum rate {res.weighted_sum_rate:.4f} bits/s/Hz  '
              f'({res.sca_iterations} SCA iterations, {res.solve_time_s:.2f} s)')
        print('user rates ' + ' '.join(f'{r:.3f}' for r in res.user_rates))
        print(f'power {res.power_w:.4f} W of {scn.p_max_w} W')
        ratio = np.asarray(res.target_gains_w) / scn.gain_thresholds_w
        print(f'min gain / threshold {ratio.min():.3g} (target {int(ratio.argmin())})')
    return 0 if res.status == 'optimal' else 1


if __name__ == '__main__':
    sys.exit(main())
