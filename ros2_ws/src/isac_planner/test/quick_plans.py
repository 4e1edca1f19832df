"""The quick scenario's plans with the real beamformer (isac_beamformer.slot_solver), reduced
iteration caps to keep the suite short: planned once per test process and shared by the
test_plan*.py modules (two modules, so that parallel test processes plan P1 and P2 at once)."""
import functools

import numpy as np
import pytest

from isac_beamformer import channel
from isac_common.scenario import load_scenario
from isac_common.units import dbm_to_w
from isac_planner import PenaltyOptions, PlannerOptions, plan
from isac_planner.trajectory import stack_beams
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel

OPTS = PlannerOptions(max_outer_iterations=2, sqp_maxiter=30,
                      penalty=PenaltyOptions(max_penalty_rounds=3))


def quick_scenario(theta_th_dbm: float | None = None):
    """The quick scenario, with every target's threshold set to ``theta_th_dbm`` if given."""
    scn = load_scenario('quick')
    return scn if theta_th_dbm is None else scn.with_threshold(dbm_to_w(theta_th_dbm))


def planned(scheme: str, theta_th_dbm: float | None = None):
    """(PlanResult, progress reports) of ``scheme`` on the quick scenario (at ``theta_th_dbm``
    if given) with :data:`OPTS`, planned once per process."""
    # One cache key per plan: lru_cache keys planned('P1') and planned('P1', None) apart.
    return _planned(scheme, theta_th_dbm)


@functools.lru_cache(maxsize=None)
def _planned(scheme: str, theta_th_dbm: float | None):
    progress = []
    res = plan(quick_scenario(theta_th_dbm), scheme, OPTS, on_progress=progress.append)
    return res, progress


def grid_gains(scn, res):
    """Received gains (12) on every RK4 grid point, each slot's beams held over its slot (both ends)."""
    W, G = stack_beams(res.beams)
    P, K = scn.num_slots, res.info['steps_per_slot']
    idx = (np.arange(P)[:, None] * K + np.arange(K + 1)[None, :]).ravel()
    pos = res.trajectory.position[idx]
    return channel.beam_pattern_gains(pos, np.repeat(W, K + 1, 0), np.repeat(G, K + 1, 0), scn)


def check_plan_meets_every_constraint(scn, scheme: str, theta_th_dbm: float | None = None) -> None:
    """A dynamic plan (P1, P2): start, goal, V_max, the control box, the gain (12) at every grid point
    (against ``scn``'s thresholds: pass ``quick_scenario(theta_th_dbm)`` with a threshold)."""
    res, _ = planned(scheme, theta_th_dbm)
    assert res.success, res.message
    tr = res.trajectory
    np.testing.assert_allclose(tr.position[0], scn.start, atol=1e-12)
    assert np.linalg.norm(tr.position[-1] - scn.goal) <= 0.5
    assert np.max(np.linalg.norm(tr.velocity, axis=1)) <= scn.v_max + 1e-3
    model = SixDofModel(scn.vehicle_params()) if scheme == 'P2' else ThreeDofModel(scn.vehicle_params())
    assert np.all(res.controls >= model.control_lower - 1e-9)
    assert np.all(res.controls <= model.control_upper + 1e-9)
    g = grid_gains(scn, res)
    assert np.all(g >= scn.gain_thresholds_w[None, :] * (1 - 1e-9))
    assert res.constraints.feasible and res.constraints.min_gain_margin_db >= -1e-8
    assert res.controls.shape == (scn.num_slots, model.nu)
    assert len(res.slot_times) == scn.num_slots + 1


def check_rate_history_and_progress(scn, scheme: str) -> None:
    """R_ave never decreases over outer iterations, progress is reported, R_ave = the grid average of (11)."""
    res, progress = planned(scheme)
    h = np.asarray(res.avg_rate_history)
    assert len(h) >= 1 and np.all(np.diff(h) >= -1e-12)
    assert res.avg_rate == pytest.approx(h[-1])
    phases = {p.phase for p in progress}
    assert {'beamforming', 'trajectory', 'done'} <= phases
    assert any(p.inner > 0 for p in progress)
    assert progress[-1].phase == 'done'
    # the reported R_ave is the time average of the planned rate on the grid
    W, G = stack_beams(res.beams)
    P, K = scn.num_slots, res.info['steps_per_slot']
    idx = (np.arange(P)[:, None] * K + np.arange(K + 1)[None, :]).ravel()
    r = channel.weighted_sum_rate(res.trajectory.position[idx], np.repeat(W, K + 1, 0), np.repeat(G, K + 1, 0), scn)
    w = np.full(K + 1, scn.slot_duration_s / K)
    w[[0, -1]] *= 0.5
    assert res.avg_rate == pytest.approx(float(np.tile(w, P) @ r) / scn.horizon_s, rel=1e-10)
