"""Per-slot ISAC beamforming: SCA + SDR of (P2.5)^(k) with Proposition 1 (paper Section III-A).

For one UAV position the slot problem (P2.2n) maximises sum_m rho_m R_m (11) over beams w_m and
the sensing covariance G_d subject to the power budget (24a)/(25a) and the received beam-pattern
gain thresholds (24b)/(25b), eq. (12).  With W_m = w_m w_m^H it becomes (P2.3); the SCA step
(P2.4)^(k) replaces -log2(I_m + sigma^2) by its linearisation (28) at the current point, with
E_m^(k) of (29); dropping the rank constraint gives the convex SDP (P2.5)^(k).  Proposition 1,
eqs. (30)-(32), turns its solution into rank-one beams with the same objective; every solve is
checked numerically (rank one, G_d PSD, objective equal, feasibility re-verified).

Slot-integrated problem (``solve_slot`` with a path (K, 2) of the slot's predicted positions, e.g.
the RK4 grid points of the slot; the beams are held over the slot):
- the objective is the slot average of the weighted sum rate, sum_q omega_q sum_m rho_m R_m(p_q),
  over ``objective_points`` quadrature points q of the path (trapezoid weights omega_q): every
  (q, m) pair is a "virtual user" with channel h_m(p_q) and weight omega_q rho_m that shares the
  covariance W_m of user m, so the SCA linearisation (28)-(29) is unchanged (one E_qm per pair);
- the gain constraints (12) are imposed at grid points in a working set of (point, target) pairs:
  after every conic solve the gains of S = sum W_m + G_d are checked at every point of the path and
  the most violated point of each violated target is added, then the step is re-solved, so the
  accepted step meets (12) at every grid point (linear in S: the problem stays convex);
- Proposition 1 with several points: the own-signal term of user m is tr(A_m W_m) with
  A_m = sum_q omega_q rho_m h_qm h_qm^H / E_qm (rank <= Q), and the other terms depend on S only.
  w~_m = W_m^(1/2) y_m with y_m the top unit eigenvector of W_m^(1/2) A_m W_m^(1/2) (for one point
  this is exactly (30)); G~_d = sum W_m + G_d - sum w~_m w~_m^H is PSD, S is unchanged (power and
  every gain constraint keep their values), and the objective changes by
  sum_m tr(A_m W_m) - lambda_max(W_m^(1/2) A_m W_m^(1/2)) >= 0: zero for one point (the paper's
  exactness, checked on every solve) and, for a slot, the measured rank-one loss reported in
  ``prop1_max_rel_error``.
- a single position (2,) is the paper's per-slot design (P2.2n) exactly (Q = K = 1).

Internals (all exact reformulations, documented where used):
- Scaling: powers by P_max and channel gains by the noise, X = W / P_max, h_m = g_m sqrt(P_max)/sigma,
  a_j = b_j / sqrt(N), c_j = Theta_j d_j^alpha / (P_max N).  Then tr(sum X + G) <= 1 and
  a_j^H S a_j >= c_j.  Each log argument is divided by E_m^(k) (helps the conic solver's residuals).
- Reduced space: every quadratic form of the problem is h^H X h or a^H X a, so components of X
  orthogonal to span{h_m, a_j} only spend power: the optimum lies in that span.  X = U Y U^H with an
  orthonormal basis U (N x r) of the numerically significant part of the span (relative SVD
  tolerance ``basis_tol``), mixed by a fixed-seed random unitary (an SVD-ordered basis made
  Clarabel unstable).  Forms through U are evaluated exactly; the truncation can only cost
  optimality, and the KKT check below detects it (then the full basis is used).
- Real embedding without structure constraints: a Hermitian r x r Y is represented by any real PSD
  Z (2r x 2r); every functional used is invariant under Z -> J Z J^T, so Y = (Z11 + Z22)/2 +
  i (Z21 - Z12)/2 is PSD with the same values (no equality constraints needed).
- Only users that receive power get a PSD block.  After each solve the full-space KKT conditions
  (dual matrices built from the solver's multipliers) are checked for every user without a block
  and for directions outside the basis; a violation adds the user / the full basis and re-solves,
  so the step is the step of the full (P2.5)^(k).

Modules, one job each: ``options`` (SolverOptions, SolverError), ``result`` (SlotResult), ``geometry``
(the scaled slot, rates), ``working_set`` (the pairs of (12) imposed), ``conic`` (basis, embedding,
conic problems), ``prop1`` (Proposition 1), ``feasibility`` (feasibility, sensing, start points),
``polish`` (beam ascents), ``step`` (one SCA step), ``warm`` (warm-start shortcuts), ``solve``
(solve_slot), ``schedule`` (solve_schedule and its worker pool).
"""
from __future__ import annotations

from .options import SolverError, SolverOptions
from .result import SlotResult, scenario_key, unreachable_message
from .schedule import SolveCancelled, SolverPool, shared_pool, shutdown_shared_pools, solve_schedule
from .solve import solve_slot
from .step import StepResult, solve_sca_step

__all__ = ['SlotResult', 'SolveCancelled', 'SolverError', 'SolverOptions', 'SolverPool', 'StepResult',
           'scenario_key', 'shared_pool', 'shutdown_shared_pools', 'solve_sca_step', 'solve_schedule',
           'solve_slot', 'unreachable_message']
