"""Typed options of the planner: the constants the paper leaves open, with documented defaults.

Exact penalty (43)-(49) constants (paper: kappa > 0, theta > 2, epsilon > 0, O in (0, 1)):
- ``kappa = 1``: weight varsigma^-kappa on the violation Gamma + Omega.  A larger kappa makes the
  penalty weight explode faster as varsigma shrinks and made SLSQP badly scaled in our trials.
- ``theta = 3`` (> 2): the cost mu varsigma^theta that drives varsigma to 0 (Remark 2).
- ``epsilon = 1``, ``O = 0.1``: the constraint relaxation varsigma^epsilon O of (44); at the paper's
  varsigma^(0) = 0.1 it tolerates a 1 % relative violation, vanishing with varsigma.
- Algorithm 2 initialisation as in the paper: mu^(0) = 10, varsigma^(0) = 0.1, varsigma_min = 1e-9,
  mu_max = 1e8; varsigma_max = 1 (box (46)); varsigma's lower box bound is varsigma_floor = 1e-12 > 0
  so that varsigma^-kappa stays finite (the "otherwise: infinity" branch of (43) is then never hit).

Scaling (the constraints are evaluated as relative violations so that the ~1e-7 W gains and the
30 m/s speed bound are commensurate): gain violation (Theta^th_j - Theta_r,j) / Theta^th_j,
speed violation (|v| - V_max) / V_max, terminal Omega (45) divided by ``terminal_scale_m``^2.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Optional


# The planned sensing margin of the online mission (``isac mission --online``, unless its params
# set ``gain_margin``): Theta_r >= 1.12 Theta^th, 0.49 dB, sized to the gain's drop over a 0.5-1 m
# tracking error at the points where (12) binds (bench/gain_sensitivity.py; docs/STUDIES.md, the
# gale study: no planned rate cost at -25 dBm). The paper's missions plan with the default.
ONLINE_GAIN_MARGIN = 0.12

# Authority headroom (issue 27): the planner plans inside a planning envelope below the physical
# one, so that the plant's tracker keeps authority for feedback (a plan on the physical envelope
# leaves none: the quick P2 plan at 68780f0 peaked at 1.9995 x hover, 60 deg tilt, and a wind 15 %
# above the gale tipped its flight 47.7 m off p_F).  Defaults measured with bench/headroom_cost.py
# (planned-rate cost in the planner README).  The acceptance test checks the physical envelope.
PLAN_ROTOR_FRACTION = 0.8      # planned xi_i^2 <= 0.8 xi_max^2: each rotor keeps 20 % of its thrust
PLAN_MAX_TILT_DEG = 50.0       # planned tilt acos(cos roll cos pitch) (P2) and attack angle chi (P1)


def check_headroom(rotor_fraction: float, max_tilt_deg: float) -> None:
    """One-line ValueError unless 0 < rotor_fraction <= 1 and 0 < max_tilt_deg <= 90."""
    if not 0.0 < rotor_fraction <= 1.0:
        raise ValueError(f'plan_rotor_fraction must be in (0, 1], got {rotor_fraction!r}')
    if not 0.0 < max_tilt_deg <= 90.0:
        raise ValueError(f'plan_max_tilt_deg must be in (0, 90], got {max_tilt_deg!r}')


@dataclass(frozen=True)
class PlanningEnvelope:
    """The vehicle envelope the planner plans in (authority headroom), in the model's units.

    - ``rotor_hi``: each rotor's xi_i^2 <= rotor_fraction * xi_max^2 (P2);
    - ``mean_rotor_hi``: the tilt limit of P2 as a bound on the mean rotor speed squared: with the
      lift (20), (xi_1^2 + ... + xi_4^2) / 4 = xi_h^2 / (cos(roll) cos(pitch)), so tilt <= t_max
      iff the mean <= xi_h^2 / cos(t_max) (inf for t_max = 90 deg: no bound);
    - ``chi_hi``: P1's attack angle chi <= min(chi_max, t_max, acos(1 / (rotor_fraction *
      max_thrust_to_weight))): the lift of (13) is m g / cos(chi), so the thrust fraction bounds chi
      too (P1 flights are flown by the rotors of the 6-DoF plant).
    Physical = rotor_fraction 1 and t_max 90 deg: rotor_hi = xi_max^2, chi_hi = chi_max, mean unbounded.
    """

    rotor_fraction: float
    max_tilt_rad: float
    rotor_hi: float            # [rad^2/s^2]
    mean_rotor_hi: float       # [rad^2/s^2]
    chi_hi: float              # [rad]

    @classmethod
    def of(cls, vehicle: Any, rotor_fraction: float, max_tilt_deg: float) -> 'PlanningEnvelope':
        check_headroom(rotor_fraction, max_tilt_deg)
        tilt = math.radians(max_tilt_deg)
        mean_hi = vehicle.hover_rotor_speed_squared / math.cos(tilt) if max_tilt_deg < 90.0 else math.inf
        thrust = rotor_fraction * vehicle.max_thrust_to_weight
        if not thrust > 1.0:
            raise ValueError(f'plan_rotor_fraction {rotor_fraction!r} x max_thrust_to_weight '
                             f'{vehicle.max_thrust_to_weight!r} must be > 1 (the planned vehicle must lift itself)')
        chi_thrust = math.acos(1.0 / thrust)
        return cls(rotor_fraction=float(rotor_fraction), max_tilt_rad=tilt,
                   rotor_hi=float(rotor_fraction * vehicle.max_rotor_speed_squared), mean_rotor_hi=float(mean_hi),
                   chi_hi=float(min(vehicle.chi_max, tilt, chi_thrust)))


@dataclass(frozen=True)
class PenaltyOptions:
    """Constants of the exact penalty function (43)-(49) and of Algorithm 2."""

    kappa: float = 1.0
    theta: float = 3.0
    epsilon: float = 1.0
    O: float = 0.1
    mu0: float = 10.0
    mu_growth: float = 10.0            # Algorithm 2 steps 3 and 9: mu <- 10 mu
    mu_max: float = 1e8
    varsigma0: float = 0.1
    varsigma_min: float = 1e-9
    varsigma_max: float = 1.0
    varsigma_floor: float = 1e-12      # lower box bound of varsigma (keeps varsigma^-kappa finite)
    terminal_scale_m: float = 1.0      # Omega (45) is measured in units of terminal_scale_m^2
    max_penalty_rounds: int = 5        # cap on the mu <- 10 mu loop of Algorithm 2 (steps 1-4)
    max_adjustments: int = 2           # cap on Algorithm 2 step 9 (parameter adjustment) rounds
    kappa_growth: float = 1.5          # step 9: kappa <- kappa_growth * kappa (stronger penalty)
    epsilon_growth: float = 1.5        # step 9: epsilon <- epsilon_growth * epsilon (tighter relaxation)

    def __post_init__(self) -> None:
        if not self.kappa > 0:
            raise ValueError('penalty.kappa must be > 0')
        if not self.theta > 2:
            raise ValueError('penalty.theta must be > 2')
        if not self.epsilon > 0:
            raise ValueError('penalty.epsilon must be > 0')
        if not 0 < self.O < 1:
            raise ValueError('penalty.O must be in (0, 1)')
        if not 0 < self.varsigma_floor <= self.varsigma_min < self.varsigma0 <= self.varsigma_max:
            raise ValueError('penalty: need 0 < varsigma_floor <= varsigma_min < varsigma0 <= varsigma_max')
        if not 0 < self.mu0 < self.mu_max or not self.mu_growth > 1:
            raise ValueError('penalty: need 0 < mu0 < mu_max and mu_growth > 1')


@dataclass(frozen=True)
class PlannerOptions:
    """Options of :func:`isac_planner.plan` (Algorithm 1, Algorithm 2/3, polishing, P0)."""

    penalty: PenaltyOptions = field(default_factory=PenaltyOptions)
    # --- Algorithm 1 (alternating optimisation)
    max_outer_iterations: int = 6
    rel_gain_tol: Optional[float] = 1e-3     # stop when (R^(v) - R^(v-1)) / R^(v-1) < rel_gain_tol
    abs_gain_tol: Optional[float] = None     # the paper's Gamma^th = 0.5 (absolute) when set
    beam_position: str = 'slot'              # 'slot': over the slot's RK4 grid; 'start' (p(tau_{n-1}), the paper), 'mid', 'end'
    # --- trajectory subproblem (P2.7)_{vartheta, varsigma} with SLSQP (Algorithm 3)
    sqp_maxiter: int = 60                    # SLSQP iterations per Algorithm 3 call (= the mission config)
    sqp_ftol: float = 1e-9
    penalty_rate_tol: float = 1e-4           # leave the mu loop early once feasible and R_ave moved less
    sqp_hopeless_iterations: int = 10        # an Algorithm 3 run stops (keeping its start) when this many
    sqp_hopeless_rel: float = 1e-3           # ... accepted iterates in a row are above Q_mu(start) (1 + this)
    polish: str = 'auto'                     # 'auto' (only if Algorithm 2 ends infeasible), 'always', 'never'
    polish_maxiter: int = 150
    polish_rounds: int = 4                   # working-set refinement rounds of the polishing step
    polish_terminal_m: float = 0.05          # polishing enforces |p(T) - p_F| <= this radius
    polish_speed_margin: float = 1e-6        # polishing enforces 1 - |v|^2 / V_max^2 >= this
    polish_stall_iterations: int = 15        # an SLSQP polish run stops when its violation did not fall for this long
    working_set_gain: float = 0.05           # (slot, target) enters the working set below this rel. margin
    working_set_speed: float = 0.05          # a grid point enters below this rel. speed margin
    working_set_rotor: float = 0.1           # (slot, rotor, side) enters within this many hover xi_h^2 of its bound
    # --- planning margins: the optimiser keeps this far inside the bounds, so that the acceptance
    # test's finer integration (between the planning grid points) stays inside too
    gain_margin: float = 2e-3                # penalty and polish ask Theta_r >= (1 + gain_margin) Theta^th
    rotor_margin: float = 2e-3               # ... and xi_i^2 within [xi_min^2, xi_max^2] shrunk by this many xi_h^2
    # --- authority headroom (the planning envelope, :class:`PlanningEnvelope`): the plan leaves the
    # tracker this much of the vehicle for feedback; the acceptance test checks the physical envelope
    plan_rotor_fraction: float = PLAN_ROTOR_FRACTION     # planned xi_i^2 <= this * xi_max^2 (P2; P1: thrust)
    plan_max_tilt_deg: float = PLAN_MAX_TILT_DEG         # planned tilt (P2) / attack angle chi (P1) <= this
    # --- acceptance of a plan (isac_planner.acceptance: Algorithm 2 step 6 and the final report)
    acceptance_refine: int = 10              # re-integrate with a step this many times finer than the plan's
    max_deviation_m: float = 0.05            # fine vs published positions at every planning grid point
    terminal_tol_m: float = 0.5
    speed_rel_tol: float = 1e-4              # |v| <= V_max (1 + speed_rel_tol) accepted (rounding)
    gain_rel_tol: float = 1e-9               # Theta_r >= Theta^th (1 - gain_rel_tol) accepted
    max_tilt_deg: float = 75.0               # tilt (6-DoF) / attack angle (3-DoF) must stay below this
    # --- control scaling of the NLP variables (SLSQP's identity start Hessian needs O(1) variables)
    six_dof_control_scale: tuple = (2e3, 2e3, 4e3)  # rad^2/s^2 per unit; useful torques are ~1 % of U_max
    three_dof_delta_box: float = 8.0 * 3.141592653589793   # heading delta in [-8 pi, 8 pi] ("wide box")
    # --- initial trajectory (documented in isac_planner.initial)
    init_maxiter: int = 60
    # --- P0 benchmark
    p0_maxiter: int = 200
    beamform_workers: int = 2
    # --- beamforming of the outer iterations after the first (warm from the beams in force; issue 25).
    # Off by default: either changes the beams of later outer iterations (same rates to ~1e-9..1e-5)
    # and so the trajectory steps' path; with 0.02 / 2.0 the quick P2 plan of the tests (2 outer
    # iterations) passes its planning tilt bound by 1.3e-3 xi_h^2 where test_headroom allows 1e-3
    # (accepted, R_ave +8.5e-6); the paper plans with 0.02 / 2.0: docs/BENCHMARKS.md (issue 25)
    beam_skip_move_m: float = 0.0            # a slot whose path moved at most this since its converged beams'
                                             # design keeps them, power and (12) re-checked at every grid point
                                             # (``SolverOptions.skip_move_m``; 0: every slot re-solved).  Measured:
                                             # kept beams lose 1e-5..2e-4 of the slot rate at 0.1 m, ~(move)^2
    beam_warm_polish_move_m: float = 0.0     # ... moved at most this: the warm beams polished at the new path,
                                             # no conic step (``SolverOptions.warm_polish_move_m``; 0: full SCA).
                                             # Measured 0.3-2 m: the SCA's slot rate to ~1e-9 (worst -2.6e-5)

    def __post_init__(self) -> None:
        if self.beam_position not in ('start', 'mid', 'end', 'slot'):
            raise ValueError("beam_position must be 'start', 'mid', 'end' or 'slot'")
        if self.polish not in ('auto', 'always', 'never'):
            raise ValueError("polish must be 'auto', 'always' or 'never'")
        if self.max_outer_iterations < 1:
            raise ValueError('max_outer_iterations must be >= 1')
        if self.acceptance_refine < 2:
            raise ValueError('acceptance_refine must be >= 2 (a finer step than the plan\'s)')
        if self.rel_gain_tol is None and self.abs_gain_tol is None:
            raise ValueError('give rel_gain_tol or abs_gain_tol')
        check_headroom(self.plan_rotor_fraction, self.plan_max_tilt_deg)

    @classmethod
    def from_params(cls, value: Callable[[str], Any]) -> 'PlannerOptions':
        """The planner node's options from a parameter getter: ``max_outer_iterations``,
        ``rel_gain_tol``, ``abs_gain_tol`` (0: off), ``sqp_maxiter``, ``beam_position``, ``workers``,
        ``gain_margin``, ``plan_rotor_fraction``, ``plan_max_tilt_deg`` (the node declares them with
        this class's defaults); the rest are the defaults."""
        abs_tol = float(value('abs_gain_tol'))
        return cls(max_outer_iterations=int(value('max_outer_iterations')), rel_gain_tol=float(value('rel_gain_tol')),
                   abs_gain_tol=abs_tol if abs_tol > 0 else None, sqp_maxiter=int(value('sqp_maxiter')),
                   beam_position=str(value('beam_position')), beamform_workers=int(value('workers')),
                   gain_margin=float(value('gain_margin')),
                   plan_rotor_fraction=float(value('plan_rotor_fraction')),
                   plan_max_tilt_deg=float(value('plan_max_tilt_deg')))

    def without_headroom(self) -> 'PlannerOptions':
        """These options with the planning envelope opened to the physical one (no headroom)."""
        return self.replace(plan_rotor_fraction=1.0, plan_max_tilt_deg=90.0)

    def envelope(self, vehicle: Any) -> 'PlanningEnvelope':
        """The planning envelope of these options for ``vehicle`` (a VehicleParams)."""
        return PlanningEnvelope.of(vehicle, self.plan_rotor_fraction, self.plan_max_tilt_deg)

    def replace(self, **kw) -> 'PlannerOptions':
        return dataclasses.replace(self, **kw)
