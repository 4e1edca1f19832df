"""Algorithm 1 with the faster beamforming of issue 25 (warm polish, skips, the process-wide pool):
the plan meets (12) at every grid point (recomputed here from the paper's formulas, not with
isac_beamformer.channel) and plans the R_ave of the exact path to 1e-3; the pool outlives the plan
and shuts down without leaving a worker.  No timing is asserted."""
import numpy as np
import psutil

from isac_beamformer import slot_solver
from isac_planner import plan
from isac_planner.trajectory import stack_beams

from quick_plans import OPTS, planned, quick_scenario

FAST = OPTS.replace(beam_skip_move_m=0.02, beam_warm_polish_move_m=2.0)


def grid_gain_ratios(scn, res):
    """Theta_r,j / Theta_j^th of (12) at every RK4 grid point (both ends of every slot), each slot's
    beams held: steering b_n = exp(j pi n z / d) of the half-wavelength ULA, (5)-(6)."""
    W, G = stack_beams(res.beams)
    P, K = scn.num_slots, res.info['steps_per_slot']
    n = np.arange(scn.num_antennas)
    out = []
    for s in range(P):
        S = np.einsum('mi,mj->ij', W[s], W[s].conj()) + G[s]
        for x in res.trajectory.position[s * K:s * K + K + 1]:
            d = np.sqrt(np.sum((scn.targets - x) ** 2, axis=1) + scn.altitude ** 2)      # (J,)
            b = np.exp(1j * np.pi * n[None, :] * scn.altitude / d[:, None])                # (J, N)
            g = np.einsum('jn,nl,jl->j', b.conj(), S, b).real / d ** scn.path_loss_exponent
            out.append(g / scn.gain_thresholds_w)
    return np.array(out)


def test_fast_beamforming_plans_the_exact_paths_rate_within_its_constraints() -> None:
    scn = quick_scenario()
    exact, _ = planned('P1')
    fast = plan(scn, 'P1', FAST)
    assert exact.success and fast.success, fast.message
    assert fast.avg_rate >= exact.avg_rate * (1 - 1e-3), (fast.avg_rate, exact.avg_rate)
    assert grid_gain_ratios(scn, fast).min() >= 1.0 - 1e-9
    # the later outer iteration really took the fast path (no conic step on polished slots)
    assert any('warm polish only' in b.message or b.skipped for b in fast.beams)
    # the process-wide pool outlives the plan; shutting it down leaves no worker
    pool = slot_solver.shared_pool(OPTS.beamform_workers)
    pids = pool.pids()
    assert pool.alive and len(pids) == OPTS.beamform_workers and all(psutil.pid_exists(p) for p in pids)
    slot_solver.shutdown_shared_pools()
    assert not pool.alive and not any(psutil.pid_exists(p) for p in pids)
