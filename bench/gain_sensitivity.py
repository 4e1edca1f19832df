#!/usr/bin/env python3
"""How much sensing gain a position error costs along a plan, its slot beams held: the sizing of a
planned gain margin (``PlannerOptions.gain_margin``) to a tracking error (docs/STUDIES.md, the gale
study).  For a cached plan (a pickled ``PlanResult``, e.g. bench/gale_study.py's cache) on its RK4
grid: the margin 10 log10(Theta_r,j / Theta_j^th) of (11) / (12) with the beams of each point's slot
(:mod:`isac_beamformer.channel`), its gradient in the horizontal position (central differences,
1 mm), and at the binding points (margin below ``--binding-db``) the worst drop over a disc of
radius r (24 directions at r/4, r/2, 3r/4 and r).  Usage (repo root)::

    ./isac exec python bench/gain_sensitivity.py /tmp/gale/paper_-25dBm_P2.pkl --radii 0.5 0.75 1

Not a test.
"""
from __future__ import annotations

import argparse
import os
import pickle
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import replan_closed_loop  # noqa: E402,F401  (its sys.path set-up for the packages)
from isac_beamformer import channel  # noqa: E402
from isac_common.scenario import load_scenario  # noqa: E402
from isac_common.simtime import slot_of  # noqa: E402
from isac_common.units import dbm_to_w, ratio_db  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('plan', help='pickled PlanResult')
    ap.add_argument('--scenario', default='paper')
    ap.add_argument('--theta-dbm', type=float, default=-25.0)
    ap.add_argument('--binding-db', type=float, default=0.05)
    ap.add_argument('--radii', type=float, nargs='+', default=[0.5, 0.75, 1.0])
    a = ap.parse_args()
    scn = load_scenario(a.scenario).with_threshold(dbm_to_w(a.theta_dbm))
    with open(a.plan, 'rb') as fh:
        res = pickle.load(fh)
    t = np.asarray(res.trajectory.t, float)
    pos = np.asarray(res.trajectory.position, float)[:, :2]
    slots = [slot_of(float(ti - t[0]), scn.slot_duration_s, scn.num_slots) for ti in t]
    W = np.stack([np.asarray(res.beams[s].w) for s in slots])
    G = np.stack([np.asarray(res.beams[s].gd) for s in slots])

    def margin(p: np.ndarray) -> np.ndarray:
        return ratio_db(channel.beam_pattern_gains(p, W, G, scn), scn.gain_thresholds_w[None, :])

    m0, h = margin(pos), 1e-3
    gx = (margin(pos + [h, 0.0]) - margin(pos - [h, 0.0])) / (2 * h)
    gy = (margin(pos + [0.0, h]) - margin(pos - [0.0, h])) / (2 * h)
    grad = np.hypot(gx, gy)                        # dB per metre, per (point, target)
    b = m0 < a.binding_db
    print(f'min margin {m0.min():+.4f} dB; {int(b.sum())} of {m0.size} (point, target) pairs below '
          f'{a.binding_db} dB; |grad| there median {np.median(grad[b]):.3f}, p90 {np.percentile(grad[b], 90):.3f}, '
          f'max {grad[b].max():.3f} dB/m')
    for r in a.radii:
        worst = np.full(int(b.sum()), np.inf)
        for rho in (0.25 * r, 0.5 * r, 0.75 * r, r):      # the disc, not only its rim (curved margins)
            for ang in np.linspace(0.0, 2 * np.pi, 24, endpoint=False):
                worst = np.minimum(worst, margin(pos + rho * np.array([np.cos(ang), np.sin(ang)]))[b])
        drop = m0[b] - worst
        print(f'disc r = {r:g} m: worst drop at the binding pairs median {np.median(drop):.3f}, '
              f'p90 {np.percentile(drop, 90):.3f}, max {drop.max():.3f} dB')


if __name__ == '__main__':
    main()
