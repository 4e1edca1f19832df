"""The slot solver's options and its error (tuning of :func:`~isac_beamformer.slot_solver.solve_slot`)."""
from __future__ import annotations

from dataclasses import dataclass


class SolverError(RuntimeError):
    """Conic solver failure that retries could not repair."""


@dataclass(frozen=True)
class SolverOptions:
    """Tuning of :func:`solve_slot`; defaults are the ones tested on the paper scenario."""

    rel_tol: float = 1e-4             # stop when |R_k - R_{k-1}| <= rel_tol * |R_k| (true sum rate)
    max_iterations: int = 60          # SCA iterations cap
    solver: str = 'CLARABEL'          # 'CLARABEL' or 'SCS' (cross-check)
    backend: str = 'auto'             # Clarabel: 'direct' (its own API), 'cvxpy' (same problem, built once
                                      # per shape) or 'auto': cvxpy for one point (measured 5-25 % less CPU
                                      # once compiled), direct for slot paths (3x less: shapes vary there)
    scs_eps: float = 1e-9
    basis_tol: float = 1e-6           # relative SVD tolerance of the reduced space (0: full space)
    drop_users: bool = True           # PSD blocks only for users that get power (KKT-checked)
    user_off_tol: float = 1e-9        # g^H W g / sigma^2 below this: user switched off in (30)
    active_sinr_tol: float = 1e-4     # users below this SINR get no PSD block in the next SDP
    max_add_users: int = 3            # users added per KKT round (small SDPs beat one 8-user SDP)
    kkt_tol: float = 1e-6             # relative tolerance of the KKT eigenvalue checks
    psd_tol: float = 1e-7             # smallest eigenvalue of G_d allowed, relative to P_max
    feas_tol: float = 1e-7            # relative slack allowed on power and sensing constraints
    seed: int = 20240601              # seed of the basis-mixing unitary
    max_retries: int = 3
    record_history: bool = True
    objective_points: int = 5         # slot mode: quadrature points of the slot-average rate
    max_slot_iterations: int = 60     # slot mode: SCA iterations per call (the ascent is slow there;
                                      # a warm start, e.g. Algorithm 1's next outer iteration, resumes it)
    ws_max_rounds: int = 25           # slot mode: working-set refinements per conic step
    ws_tol: float = 1e-8              # slot mode: a grid gain below (1 - ws_tol) Theta_th is added
    ws_bind_tol: float = 1e-3         # slot mode: before each conic step, add each target's lowest grid point
                                      # if its gain ratio at the linearisation point is below 1 + ws_bind_tol
                                      # (0: off)
    ws_seed: str = 'far'              # slot mode: initial working set per target: its farthest grid
                                      # point ('far') or that and both path ends ('ends')
    repair_max: float = 1e-4          # slot mode: relative gain shortfall repaired by mixing in S*
    polish: bool = True               # slot mode: after SCA step ``polish_after`` and every later one,
                                      # ascend the rank-one beams to a stationary point of the slot rate
                                      # (L-BFGS on the power sphere, G_d fixed or 0, (12) re-checked at
                                      # every grid point); the next SCA step verifies the polished point
    polish_after: int = 1             # slot mode: first SCA step followed by a polish (the SDP steps
                                      # choose the users / the basin, the polish climbs it; measured at
                                      # -20 dBm: 1 saves SDPs where 2 waited, same rates)
    polish_maxiter: int = 600         # L-BFGS iterations per polish
    polish_min_ratio: float = 1.05    # polish only iterates whose smallest grid gain ratio (12) exceeds this
    polish_sensing: bool = True       # slot mode: where sensing binds (grid gain ratio < polish_min_ratio) or
                                      # the ascent breaks (12), polish with (12) imposed at every grid point
                                      # (SLSQP on the beams, :func:`_ascend_beams_sensing`) instead of declining
    polish_sensing_maxiter: int = 200 # SLSQP iterations of that polish
    polish_sensing_first: bool = True # ... also right after the cold start's beam-space first step (False: only
                                      # after the first SCA step, one more conic solve where sensing binds).
                                      # Measured on 12 bench slots at -20 / -15 dBm against polish_sensing=False:
                                      # CPU p95 0.40 / 1.56 s (False: 0.69 / 1.44 s); 5-point objective -0.58 % ..
                                      # +33 % per slot (False: 0 .. +0.43 %, the old path's stationary points)
    polish_first: bool = True         # slot mode, cold start: replace the first SDP step by its rank-one
                                      # beam-space counterpart (then polished; verified by the next step)
    guess_users: bool = True          # slot mode: PSD blocks of the first step for the users predicted by
                                      # :func:`_guess_users` (a speed choice only: KKT-checked)
    guess_share: float = 1e-3         # ... users with at least this share of the power there
    mix_first: bool = True            # slot mode, cold start: where the beam-space first step misses (12)
                                      # (sensing binds), mix the max-min covariance S* into it (enough for
                                      # the polish's polish_min_ratio, else for (12)) instead of starting
                                      # all-sensing (measured at -20 dBm: CPU median 0.86 -> 0.21 s)
    path_gain_margin: float = 2e-3    # slot mode: (12) is imposed as Theta_r >= (1 + margin) Theta_th at
                                      # the grid points (capped at the max-min level t* when 1 <= t* < 1 + margin),
                                      # so that it holds between them too: beams exactly binding at the 10 ms
                                      # grid points dipped 1.6e-5 (relative) below Theta_th between them on the
                                      # paper scenario at -15 dBm (1 ms check); the planner passes its gain_margin
    skip_move_m: float = 0.0          # slot mode, warm start a converged SlotResult of the same scenario (users,
                                      # targets, thresholds: :func:`scenario_key`) designed for a path of the same
                                      # length: when no grid point moved more than this [m] since, and the warm
                                      # beams still meet the power budget and (12) at the design level at every
                                      # grid point of the new path (re-checked here), they are returned without a
                                      # conic solve, with rates (11) and gains (12) recomputed at the new path
                                      # (``SlotResult.skipped``).  0: off (every slot is solved)
    warm_polish_move_m: float = 0.0   # slot mode, warm start as for ``skip_move_m`` (converged, same key, same
                                      # length) but moved up to this [m] since its design: no SCA (conic) step,
                                      # only the polish of the warm beams at the new path (the ascent of
                                      # :func:`_polish`, (12) imposed and re-checked at every grid point); the
                                      # result keeps the warm start's design path, so a later call beyond this
                                      # distance from the last SCA-verified path runs the full SCA.  0: off
