"""The faster schedule paths (issue 25): skipped slots, the persistent worker pool.

A skipped slot (``SolverOptions.skip_move_m``) must carry exactly what a solved one would: its rate
(11) and gains (12) at the new path, re-checked at every grid point.  Every number here is
recomputed from the paper's formulas ((4)-(7) channels, (10)-(12)), independently of
isac_beamformer.channel and of the solver's scaled internals.  No timing is asserted.
"""
import multiprocessing as mp
import os

import numpy as np
import psutil
import pytest

from isac_beamformer import slot_solver as ss
from isac_common.scenario import load_scenario

SCN = load_scenario('paper')
K = 51                       # RK4 grid points of one 0.5 s slot
MARGIN = ss.SolverOptions().path_gain_margin
BINDING_TH = 1e-4            # W: sensing binds near (450, 525)


def path(p0, v, k=K):
    t = np.linspace(0.0, 1.0, k)[:, None]
    return np.asarray(p0, float) + t * np.asarray(v, float)


def steering(pos, q, scn):
    d = float(np.sqrt((pos[0] - q[0]) ** 2 + (pos[1] - q[1]) ** 2 + scn.altitude ** 2))
    n = np.arange(scn.num_antennas)
    return np.exp(1j * np.pi * n * scn.altitude / d), d          # (5)-(6)


def slot_rate(p, w, gd, scn):
    """Trapezoid slot average over every grid point of sum_m rho_m log2(1 + phi_m), (10)-(11)."""
    vals = []
    for x in p:
        tot = 0.0
        for m in range(scn.num_users):
            b, d = steering(x, scn.users[m], scn)
            g = np.sqrt(scn.beta0 / d ** scn.path_loss_exponent) * b          # (4), (7)
            sig = abs(np.vdot(g, w[m])) ** 2
            itf = sum(abs(np.vdot(g, w[i])) ** 2 for i in range(scn.num_users) if i != m)
            itf += np.vdot(g, gd @ g).real
            tot += scn.user_weights[m] * np.log2(1.0 + sig / (itf + scn.noise_power_w))
        vals.append(tot)
    wt = np.ones(len(vals))
    wt[0] = wt[-1] = 0.5
    return float(np.dot(wt, vals) / wt.sum())


def min_gain_ratio(p, w, gd, scn):
    """min over every grid point and target of Theta_r,j / Theta_j^th, eq. (12)."""
    S = np.einsum('mi,mj->ij', w, w.conj()) + gd
    r = []
    for x in p:
        for j, q in enumerate(scn.targets):
            b, d = steering(x, q, scn)
            r.append(np.vdot(b, S @ b).real / d ** scn.path_loss_exponent / scn.gain_thresholds_w[j])
    return float(min(r))


def power(w, gd):
    return float(np.sum(np.abs(w) ** 2) + np.trace(gd).real)


def converged_slot(scn, p):
    res = ss.solve_slot(scn, p)
    assert res.ok and res.converged, res.message
    return res


@pytest.mark.parametrize('th', [1e-7, BINDING_TH])
def test_skipped_slots_reach_the_constraints_and_rates_of_the_exact_path(th) -> None:
    scn = SCN.with_threshold(th)
    old = path((450.0, 525.0), (0.0, -15.0))
    warm = converged_slot(scn, old)
    new = old + np.array([0.03, -0.04])                   # every grid point moved 0.05 m
    fast = ss.solve_slot(scn, new, warm_start=warm, options=ss.SolverOptions(skip_move_m=0.1))
    exact = ss.solve_slot(scn, new, warm_start=warm)      # the same slot, really re-solved
    # skipped exactly where the warm beams still meet (12) at the design level on the new path
    # (at BINDING_TH they bind at the margin: a 5 cm move breaks it, and the slot is solved)
    r_warm = min_gain_ratio(new, warm.w, warm.gd, scn)
    assert fast.skipped == (r_warm >= 1.0 + MARGIN), (r_warm, fast.message)
    assert abs(r_warm / (1.0 + MARGIN) - 1.0) > 1e-6          # not a tie at the tolerance
    assert fast.skipped == (th == 1e-7)
    assert not exact.skipped and exact.ok and exact.sdp_solves >= 1
    assert fast.ok and (fast.sdp_solves == 0) == fast.skipped
    for r in (fast, exact):
        # (12) at the design level at every grid point of the NEW path; power within P_max
        assert min_gain_ratio(new, r.w, r.gd, scn) >= (1.0 + MARGIN) * (1 - 1e-6)
        assert power(r.w, r.gd) <= scn.p_max_w * (1 + 1e-6)
        # the reported figures are those of the new path
        assert r.weighted_sum_rate == pytest.approx(slot_rate(new, r.w, r.gd, scn), rel=1e-9)
        assert r.min_gain_ratio == pytest.approx(min_gain_ratio(new, r.w, r.gd, scn), rel=1e-9)
    if not fast.skipped:
        assert np.array_equal(fast.design_path, new)     # solved: designed for the new path
        return
    # the skipped slot's rate is the exact path's, to the SCA's own stopping tolerance
    assert slot_rate(new, fast.w, fast.gd, scn) == pytest.approx(slot_rate(new, exact.w, exact.gd, scn), rel=1e-3)
    # the skip keeps measuring from the design path: a second small move adds up
    again = ss.solve_slot(scn, new + np.array([0.09, 0.0]), warm_start=fast, options=ss.SolverOptions(skip_move_m=0.1))
    assert np.array_equal(fast.design_path, old)
    assert not again.skipped and again.ok      # 0.126 m from the design in all: re-solved


@pytest.mark.parametrize('th, p0, v', [(1e-7, (450.0, 525.0), (0.0, -15.0)),
                                        (10 ** -4.5, (700.0, 650.0), (5.0, 12.0))])   # -15 dBm: (12) binds
def test_warm_polish_reaches_the_constraints_and_rates_of_the_sca_on_the_same_slot(th, p0, v) -> None:
    scn = SCN.with_threshold(th)
    old = path(p0, v)
    warm = converged_slot(scn, old)
    new = old + np.array([0.6, 0.8])                      # every grid point moved 1 m
    fast = ss.solve_slot(scn, new, warm_start=warm, options=ss.SolverOptions(warm_polish_move_m=2.0))
    exact = ss.solve_slot(scn, new, warm_start=warm)      # SCA (conic steps) from the same warm start
    assert fast.ok and exact.ok and 'warm polish only' in fast.message, fast.message
    assert fast.sdp_solves == 0 and exact.sdp_solves >= 1 and not fast.skipped
    for r in (fast, exact):
        assert min_gain_ratio(new, r.w, r.gd, scn) >= (1.0 + MARGIN) * (1 - 1e-6)
        assert power(r.w, r.gd) <= scn.p_max_w * (1 + 1e-6)
        assert r.weighted_sum_rate == pytest.approx(slot_rate(new, r.w, r.gd, scn), rel=1e-9)
    assert slot_rate(new, fast.w, fast.gd, scn) == pytest.approx(slot_rate(new, exact.w, exact.gd, scn), rel=1e-4)
    # the polish keeps the last SCA design as its reference: 2 m further on, the SCA runs again
    assert np.array_equal(fast.design_path, old)
    far = ss.solve_slot(scn, new + np.array([1.2, 1.6]), warm_start=fast,
                        options=ss.SolverOptions(warm_polish_move_m=2.0))
    assert 'warm polish only' not in far.message and far.sdp_solves >= 1 and far.ok


def test_a_skip_rechecks_the_gains_and_solves_where_they_fail() -> None:
    scn = SCN.with_threshold(BINDING_TH)
    old = path((450.0, 525.0), (0.0, -15.0))
    warm = converged_slot(scn, old)
    assert min_gain_ratio(old, warm.w, warm.gd, scn) < 1.0 + 2 * MARGIN      # sensing binds here
    # the same result with 1 % less sensing power: (12) now fails on the path, everything else
    # (converged, scenario key, design path) says skip
    from dataclasses import replace
    weak = replace(warm, gd=0.99 * warm.gd, w=np.sqrt(0.99) * warm.w)
    assert min_gain_ratio(old, weak.w, weak.gd, scn) < 1.0 + MARGIN
    res = ss.solve_slot(scn, old, warm_start=weak, options=ss.SolverOptions(skip_move_m=1.0))
    assert not res.skipped and res.ok and res.sdp_solves >= 1
    assert min_gain_ratio(old, res.w, res.gd, scn) >= (1.0 + MARGIN) * (1 - 1e-6)


def test_no_skip_across_scenarios_moves_or_unconverged_results() -> None:
    old = path((450.0, 525.0), (0.0, -15.0))
    warm = converged_slot(SCN, old)
    opts = ss.SolverOptions(skip_move_m=0.1, max_slot_iterations=1)
    # other users (same count): the key differs, the slot is solved
    other = SCN.replace(users=(np.asarray(SCN.users) + np.array([5.0, 0.0])).tolist())
    assert ss.scenario_key(other) != ss.scenario_key(SCN)
    assert not ss.solve_slot(other, old, warm_start=warm, options=opts).skipped
    # moved beyond the tolerance
    assert not ss.solve_slot(SCN, old + np.array([0.2, 0.0]), warm_start=warm, options=opts).skipped
    # a warm start stopped by its iteration cap is not converged: solved again
    from dataclasses import replace
    assert not ss.solve_slot(SCN, old, warm_start=replace(warm, converged=False), options=opts).skipped
    # the same scenario within the tolerance: skipped
    assert ss.solve_slot(SCN, old, warm_start=warm, options=opts).skipped


def children_pids() -> set:
    return {c.pid for c in psutil.Process(os.getpid()).children(recursive=True)}


def test_persistent_pool_survives_calls_gives_the_same_results_and_shuts_down_cleanly() -> None:
    t = np.linspace(0.0, 1.0, 4)
    pos = np.stack([450 + 100 * t, 525 - 60 * np.sin(np.pi * t)], axis=1)
    fresh = ss.solve_schedule(SCN, pos, workers=2, chunk_size=2)         # a pool of its own
    pool = ss.SolverPool(2)
    try:
        st1: dict = {}
        first = ss.solve_schedule(SCN, pos, pool=pool, chunk_size=2, stats=st1)
        pids = pool.pids()
        assert len(pids) == 2 and st1['pool_started'] and pool.starts == 1
        st2: dict = {}
        second = ss.solve_schedule(SCN, pos, pool=pool, chunk_size=2, stats=st2)
        assert pool.pids() == pids and not st2['pool_started'] and pool.starts == 1    # the same workers
        assert all(psutil.pid_exists(p) for p in pids)
        for a, b, c in zip(fresh, first, second):
            assert a.status == b.status == c.status == 'optimal'
            assert np.array_equal(a.w, b.w) and np.array_equal(b.w, c.w) and np.array_equal(a.gd, c.gd)
        # a cancelled call terminates the workers; the next call starts a new pool
        with pytest.raises(ss.SolveCancelled):
            ss.solve_schedule(SCN, pos, pool=pool, chunk_size=2, should_stop=lambda: True)
        assert not pool.alive and not any(psutil.pid_exists(p) and psutil.Process(p).status() != 'zombie'
                                          for p in pids)
        again = ss.solve_schedule(SCN, pos, pool=pool, chunk_size=2)
        assert pool.starts == 2 and [r.weighted_sum_rate for r in again] == [r.weighted_sum_rate for r in first]
        pids = pool.pids()
    finally:
        pool.shutdown()
    assert not pool.alive and pool.pids() == []
    assert not any(psutil.pid_exists(p) for p in pids)
    # no worker left among this process's children (multiprocessing's forkserver may stay)
    # (another test's shared pool in this process may still run: only this pool's workers count)
    assert not (set(pids) & children_pids()) and not any(c.pid in pids for c in mp.active_children())


def test_shared_pool_is_one_per_size_and_shuts_down() -> None:
    a, b = ss.shared_pool(2), ss.shared_pool(2)
    assert a is b and ss.shared_pool(3) is not a
    t = np.linspace(0.0, 1.0, 4)
    pos = np.stack([450 + 100 * t, 525 - 60 * np.sin(np.pi * t)], axis=1)
    ss.solve_schedule(SCN, pos, pool=a, chunk_size=2)
    pids = a.pids()
    assert len(pids) == 2
    ss.shutdown_shared_pools()
    assert not any(psutil.pid_exists(p) for p in pids) and not mp.active_children()
