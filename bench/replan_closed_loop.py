#!/usr/bin/env python3
"""Offline closed loop of receding-horizon replanning (no ROS graph): the plant and the planner's
replan session composed as the nodes compose them, on one plan, open loop vs replanning.

- the plan: Algorithm 1 (isac_planner.plan) with the options of the graph test
  (tests/test_replan.py: one outer iteration, 30 SQP iterations, beams in-process), cached in
  ``--cache`` (a pickle) so that several flights share it;
- the plant: uav_dynamics_sim.plant.PlantSimulator with the tracker of the plan
  (conversions.flight_from_plan of the record's isac_common.plan.Plan, isac_planner.conversions.plan_of:
  what the plant node builds from the plan messages), the disturbances of ``--wind`` / ``--gust`` / ``--noise`` and
  ``--seed``, 100 Hz control, 1 kHz physics;
- replanning: isac_planner.replan_session.ReplanSession fed every odometry sample (the plant's
  odometry message), ``replan_once`` at every boundary the session would replan for, with the
  measurement of the boundary itself (zero latency: the replan is in time by construction); a
  revision goes through the plant's own path (its Plan, conversions.revision_reference,
  plan_adoption.Adoptions: adopted at its first slot's boundary).  ``--late N`` drops the N-th
  attempt as the graph test's delayed replan is dropped.

Reported per flight: final error |p(T) - p_F|, tracking RMS and max (horizontal distance to the
reference *in force*, i.e. the revision the tracker flies), the distance to revision 0 along
the flight, and the revisions the plant refused (a reference that is not finite, as
plan_adoption.RevisionIntake.ready refuses it).  ``fly(..., trace=True)`` also returns the flown
samples for the sensing figures of bench/gale_study.py.  Usage (repo root)::

    ./isac exec python bench/replan_closed_loop.py --seeds 3 4 5 [--disturbance-estimate none]

Prints figures and (``--json``) writes them; not a test.
"""
from __future__ import annotations

import argparse
import json
import os
import pickle
import sys
import threading
import time

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
for _pkg in ('isac_common', 'uav_dynamics_sim', 'isac_beamformer', 'isac_planner'):
    _p = os.path.join(_ROOT, 'ros2_ws', 'src', _pkg)
    if _p not in sys.path:
        sys.path.insert(0, _p)

import numpy as np  # noqa: E402

from isac_common.scenario import load_scenario  # noqa: E402
from isac_planner import PlannerOptions  # noqa: E402
from isac_planner.conversions import plan_of  # noqa: E402
from isac_planner.replan_session import ReplanSession, ReplanSettings, replan_action  # noqa: E402
from uav_dynamics_sim.controller import TrackerGains  # noqa: E402
from uav_dynamics_sim.conversions import flight_from_plan, odometry_msg, revision_reference, stamp  # noqa: E402
from uav_dynamics_sim.disturbances import Disturbances  # noqa: E402
from uav_dynamics_sim.plan_adoption import Adoptions, ReadyRevision  # noqa: E402
from uav_dynamics_sim.plant import PlantSimulator  # noqa: E402

TEST_OPTIONS = dict(max_outer_iterations=1, sqp_maxiter=30, beamform_workers=1)


def get_plan(scn, scheme: str, cache: str, options: PlannerOptions | None = None):
    """The plan of ``scheme`` on ``scn`` (``options``; default: the graph test's), from ``cache``
    when it exists, else planned and written there."""
    if cache and os.path.exists(cache):
        with open(cache, 'rb') as fh:
            return pickle.load(fh)
    from isac_planner.planner import plan
    t0 = time.monotonic()
    res = plan(scn, scheme, options or PlannerOptions(**TEST_OPTIONS))
    print(f'planned {scheme} in {time.monotonic() - t0:.1f} s: R_ave {res.avg_rate:.4f}, status {res.status}',
          flush=True)
    if cache:
        with open(cache, 'wb') as fh:
            pickle.dump(res, fh)
    return res


def fly(scn, res, dist: Disturbances, settings: ReplanSettings | None, late_attempt: int = 0,
        options: PlannerOptions | None = None, bumpless: bool = True, trace: bool = False) -> dict:
    """One flight of ``res``; ``settings`` None: open loop (revision 0 only); ``bumpless``: the
    plant's switch (plan_adoption.Adoptions.adopt).  ``trace``: also return, under 'trace', the
    flown samples (plan time ``t``, true horizontal position ``pos``, the revision in force
    ``revision``) and ``records`` {revision: its isac_common.plan.Plan (``first_slot``, ``beams``)}."""
    params, gains = scn.vehicle_params(), TrackerGains()
    plan0 = plan_of(res, scn)
    flight = flight_from_plan(plan0, params, gains)
    sim = PlantSimulator(flight.x0, params, flight.tracker, dist, t0=flight.t0)
    Ts, P = scn.slot_duration_s, scn.num_slots
    adoptions = Adoptions()
    records = {0: plan0}                    # revision -> its Plan (revision 0: the plan itself)
    session = None
    outcomes, latencies, messages = [], [], []
    if settings is not None:
        opts = options or PlannerOptions(**TEST_OPTIONS)
        session = ReplanSession(scn, settings, lambda: opts)
        session.begin(res)
    stop = threading.Event()

    refused = []

    def publish(rec) -> None:
        try:
            plan = plan_of(rec, scn)
            ref, ff = revision_reference(plan, params)
        except ValueError as exc:   # the plant refuses it (RevisionIntake.ready): the plan in force stays
            refused.append((int(rec.revision), str(exc)))
            return
        adoptions.add(ReadyRevision(int(rec.revision), int(rec.first_slot), ref, ff))
        records[plan.revision] = plan

    def report(r) -> None:
        outcomes.append((r.first_slot, r.outcome))
        latencies.append(r.latency_s)
        messages.append(r.message)

    n_steps = int(round(flight.horizon_s / sim.period))
    t0 = sim.t
    err_ref, err_nom, xs, ts, revs = [], [], [], [], []
    nominal_ref = flight.tracker.reference
    done_slot, attempts = -1, 0
    for k in range(n_steps + 1):
        t_rel = sim.t - t0
        x_true = sim.x.copy()
        ref_state = sim.tracker.reference_state(sim.t)
        err_ref.append(float(np.hypot(*(x_true[:2] - ref_state[:2]))))
        err_nom.append(float(np.hypot(*(x_true[:2] - np.asarray(nominal_ref.sample(sim.t)[:2])))))
        xs.append(x_true)
        ts.append(t_rel)
        revs.append(adoptions.revision)
        if k == n_steps:
            break
        if session is not None:
            # the odometry sample the plant publishes at this time (conversions.sample_msgs: the
            # true state; the odometry noise is the tracker's measurement)
            odom = odometry_msg(sim.x, stamp(t_rel), scn.altitude)
            if sim.last_output is not None:       # /uav/control: the control applied up to now
                session.observe_control(sim.last_applied)
            session.observe(odom, t_rel)
            s = session.odom_slot
            if s > done_slot and s < P:
                done_slot = s
                if replan_action(s, P, settings) == 'replan':
                    attempts += 1
                    if late_attempt and attempts == late_attempt:
                        session.attempts += 1
                        outcomes.append((s + 1, 'late'))
                    else:
                        session.replan_once(s + 1, odom, t_rel, stop, publish, report)
        if adoptions.pending:
            item, _ = adoptions.due(t_rel, Ts)
            if item is not None:
                adoptions.adopt(sim.tracker, item, Ts, bumpless)
        sim.step()
        if not np.all(np.isfinite(sim.x)):
            return dict(final_error_m=float('inf'), diverged=True, outcomes=outcomes)
    err_ref = np.array(err_ref)
    per_slot = [float(np.sqrt(np.mean(err_ref[i * len(err_ref) // P:(i + 1) * len(err_ref) // P] ** 2)))
                for i in range(P)]
    out = dict(final_error_m=float(np.hypot(*(sim.x[:2] - np.asarray(scn.goal)))),
                slot_rms_m=per_slot,
                external_accel=None if session is None or session.external_accel is None
                else [float(v) for v in session.external_accel],
                tracking_rms_m=float(np.sqrt(np.mean(err_ref ** 2))), tracking_max_m=float(err_ref.max()),
                tracking_rms_from_slot3_m=float(np.sqrt(np.mean(err_ref[3 * len(err_ref) // P:] ** 2))),
                nominal_rms_m=float(np.sqrt(np.mean(np.square(err_nom)))),
                adopted=[r for r, _ in adoptions.adopted[1:]], outcomes=outcomes, refused_revisions=refused,
                outcome_messages=messages,
                replan_latency_median_s=float(np.median(latencies)) if latencies else float('nan'),
                saturation_time_s=sim.saturation_time_s, diverged=False)
    if trace:
        out['trace'] = dict(t=np.array(ts), pos=np.array(xs)[:, :2], revision=np.array(revs), records=records)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--scenario', default='quick')
    ap.add_argument('--scheme', default='P1')
    ap.add_argument('--cache', default='/tmp/replan_closed_loop_quick_P1.pkl')
    ap.add_argument('--wind', type=float, nargs=2, default=(14.0, -10.0), help='constant wind force [N]')
    ap.add_argument('--gust', type=float, default=0.0, help='gust std [N]')
    ap.add_argument('--noise', type=float, nargs=2, default=(0.0, 0.0), help='odometry noise: m, m/s')
    ap.add_argument('--seeds', type=int, nargs='+', default=[3])
    ap.add_argument('--horizon', type=int, default=3, help='replan_horizon_slots (graph test: 3)')
    ap.add_argument('--sqp-maxiter', type=int, default=5, help='replan_sqp_maxiter (graph test: 5)')
    ap.add_argument('--prediction', default='tracking')
    ap.add_argument('--disturbance-estimate', default=None,
                    help='replan_disturbance (none | estimate); default: the session default')
    ap.add_argument('--late', type=int, default=2, help='drop this replan attempt (graph test: 2; 0: none)')
    ap.add_argument('--no-bumpless', action='store_true', help="the plant's switch without the bumpless integrator")
    ap.add_argument('--json', default=None)
    a = ap.parse_args()
    scn = load_scenario(a.scenario)
    res = get_plan(scn, a.scheme, a.cache)
    kw = dict(horizon_slots=a.horizon, sqp_maxiter=a.sqp_maxiter, prediction=a.prediction)
    if a.disturbance_estimate is not None:
        kw['disturbance'] = a.disturbance_estimate
    settings = ReplanSettings(**kw)
    rows = []
    for seed in a.seeds:
        dist = Disturbances(wind_force_n=tuple(a.wind), gust_std_n=a.gust, odom_pos_std_m=a.noise[0],
                            odom_vel_std_mps=a.noise[1], seed=seed)
        for mode in ('open loop', 'replan'):
            t0 = time.monotonic()
            r = fly(scn, res, dist, None if mode == 'open loop' else settings, a.late, bumpless=not a.no_bumpless)
            r.update(seed=seed, mode=mode, wall_s=time.monotonic() - t0)
            rows.append(r)
            print(f"seed {seed} {mode:9s}: final {r['final_error_m']:.3f} m, tracking RMS "
                  f"{r.get('tracking_rms_m', float('nan')):.3f} (from slot 3 "
                  f"{r.get('tracking_rms_from_slot3_m', float('nan')):.3f}) max {r.get('tracking_max_m', float('nan')):.3f} m, "
                  f"to rev 0 RMS {r.get('nominal_rms_m', float('nan')):.3f} m, adopted {r.get('adopted')}, "
                  f"{r['wall_s']:.1f} s", flush=True)
            print('   per-slot tracking RMS ' + ' '.join(f'{v:.2f}' for v in r.get('slot_rms_m', [])) +
                  f"; last a_ext estimate {r.get('external_accel')}", flush=True)
    for mode in ('open loop', 'replan'):
        rs = [r for r in rows if r['mode'] == mode and not r['diverged']]
        if rs:
            f = lambda k: ' / '.join(f'{fn(np.array([r[k] for r in rs])):.3f}' for fn in (np.median, np.mean, np.max))  # noqa: E731
            print(f'{mode:9s} over {len(rs)} seeds (median / mean / max): final {f("final_error_m")} m, tracking RMS '
                  f'{f("tracking_rms_m")} m, from slot 3 {f("tracking_rms_from_slot3_m")} m')
    print(f'load average {os.getloadavg()}')
    if a.json:
        with open(a.json, 'w') as fh:
            json.dump(dict(args=vars(a), rows=rows, loadavg=os.getloadavg()), fh, indent=1)


if __name__ == '__main__':
    main()
