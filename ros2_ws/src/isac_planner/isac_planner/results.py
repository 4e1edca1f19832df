"""Result and progress records of the planner (scipy.optimize style)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Optional

import numpy as np


@dataclass
class PlannerProgress:
    """One progress report, emitted at every outer (Algorithm 1) and inner (Algorithm 2/3) iteration.

    ``phase``: 'init', 'beamforming', 'trajectory', 'polish', 'done'.  ``penalty`` is mu of (43)
    (0 outside the penalty loop); ``max_constraint_violation`` the largest relative violation of
    (38b)/(38c) over the integration grid, or the terminal error in metres, whichever is larger.
    """

    scheme: str
    phase: str
    outer: int
    inner: int
    avg_rate: float
    penalty: float
    max_constraint_violation: float
    elapsed_s: float
    converged: bool = False
    message: str = ''


ProgressCallback = Callable[[PlannerProgress], None]


@dataclass
class FineTrajectory:
    """Planned trajectory on the RK4 grid: ``t`` (K,), ``position``/``velocity``/``acceleration`` (K, 2),
    ``attitude`` (K, 3) roll/pitch/yaw (zeros for the 3-DoF model and P0)."""

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    attitude: np.ndarray
    state: Optional[np.ndarray] = None   # full model state (K, nx), None for P0


@dataclass
class ConstraintReport:
    """Constraint check of a plan with the planned beams.

    P1/P2: the acceptance test of :mod:`isac_planner.acceptance` (controls re-integrated with a
    ``acceptance_step_s`` step, every constraint at every fine point); P0: its own problem's
    constraints (22) at the waypoints, gains between waypoints for information.
    """

    max_speed: float
    v_max: float
    min_gain_margin_db: float            # min over points and targets of 10 log10(Theta_r / Theta^th)
    min_gain_margin_rel: float           # same as Theta_r / Theta^th - 1
    worst_gain_time_s: float
    terminal_error_m: float
    control_bound_ratio: float           # max_i |u_i| / U_i^max (6-DoF), chi / chi_max (3-DoF); 0 for P0
    start_error_m: float
    speed_ok: bool
    gain_ok: bool
    terminal_ok: bool
    controls_ok: bool
    rotor_ok: Optional[bool] = None      # 6-DoF: xi_min^2 <= xi_i^2 <= xi_max^2 at every fine point
    tilt_ok: bool = True
    discretisation_ok: bool = True       # fine re-integration within max_deviation_m of the plan
    max_rotor_sq_hover: float = float('nan')   # max_i xi_i^2 / xi_h^2 (6-DoF)
    min_rotor_sq_hover: float = float('nan')
    max_tilt_deg: float = float('nan')
    max_deviation_m: float = float('nan')
    acceptance_step_s: float = float('nan')
    violation_texts: list = field(default_factory=list)   # one line per failed check (which, where, how much)
    waypoint_min_gain_margin_db: Optional[float] = None   # P0: at its waypoints only (22a)

    @property
    def feasible(self) -> bool:
        return bool(self.speed_ok and self.gain_ok and self.terminal_ok and self.controls_ok
                    and self.rotor_ok is not False and self.tilt_ok and self.discretisation_ok)

    def violations(self) -> list[str]:
        if self.violation_texts:
            return list(self.violation_texts)
        out = []
        if not self.terminal_ok:
            out.append(f'terminal error {self.terminal_error_m:.3g} m')
        if not self.speed_ok:
            out.append(f'max speed {self.max_speed:.6g} > V_max {self.v_max:g} m/s')
        if not self.gain_ok:
            out.append(f'beam-pattern gain {self.min_gain_margin_db:.3g} dB below threshold at t = '
                       f'{self.worst_gain_time_s:.3f} s')
        if not self.controls_ok:
            out.append(f'controls outside bounds (ratio {self.control_bound_ratio:.4g})')
        return out


# Start of the status message of a plan that is published although it fails its acceptance test
# (phase 'failed'): a client may still fly it on purpose (``isac mission --fly-infeasible``).
INFEASIBLE_PLAN_PREFIX = 'plan published but infeasible: '


@dataclass
class PlanResult:
    """Outcome of :func:`isac_planner.plan`.

    ``status``: 0 converged and feasible; 1 outer-iteration cap reached (feasible); 2 a step would
    have lowered R_ave and the better iterate was kept (feasible); 3 the plan violates a constraint
    (see ``message`` and ``constraints``); 4 error.  ``success`` is True iff the plan satisfies every
    constraint of the acceptance test.
    """

    status: int
    success: bool
    message: str
    nit: int
    scheme: str
    model: str                                # a vehicle model id (uav_dynamics_sim.vehicle_models) or 'none' (P0)
    controls: np.ndarray                      # (P, nu); (P, 0) for P0
    slot_times: np.ndarray                    # (P + 1,)
    initial_state: np.ndarray
    trajectory: FineTrajectory
    beams: list                               # per slot results (SlotResult-like: .w, .gd, ...)
    avg_rate: float                           # planned R_ave (time average over the RK4 grid)
    avg_rate_history: list = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    constraints: Optional[ConstraintReport] = None
    waypoints: Optional[np.ndarray] = None    # (P + 1, 2) positions at the slot boundaries
    info: dict = field(default_factory=dict)

    def __repr__(self) -> str:  # the arrays are long; keep the summary readable
        return (f'PlanResult(scheme={self.scheme!r}, status={self.status}, success={self.success}, '
                f'avg_rate={self.avg_rate:.6g}, nit={self.nit}, message={self.message!r})')


def emit(cb: Optional[ProgressCallback], **kw: Any) -> None:
    """Call the progress callback if there is one (a failing callback must not kill the plan)."""
    if cb is None:
        return
    try:
        cb(PlannerProgress(**kw))
    except Exception:  # noqa: BLE001 - user callback; progress is best effort
        pass


def status_and_message(status: int, report: ConstraintReport, nit: int, max_outer: int,
                       scheme_note: str = '') -> tuple[int, str]:
    """Final (status, message) of a plan from the Algorithm 1 outcome and the constraint report."""
    if not report.feasible:
        return 3, f'{scheme_note}plan violates constraints: ' + '; '.join(report.violations())
    if status == 0:
        return 0, f'converged after {nit} outer iterations'
    if status == 2:
        return 2, 'stopped: a step would lower R_ave, kept the better iterate'
    return status, f'outer-iteration cap {max_outer} reached'


def failed_progress(scheme: str, message: str, elapsed_s: float) -> PlannerProgress:
    """The progress report of a planning run that produced no plan."""
    return PlannerProgress(scheme=scheme, phase='failed', outer=0, inner=0, avg_rate=float('nan'), penalty=0.0,
                           max_constraint_violation=float('nan'), elapsed_s=elapsed_s, message=message)


def retry_progress(scheme: str, message: str, elapsed_s: float) -> PlannerProgress:
    """The progress report of a beamformer call that was answered "busy" and will be retried."""
    return PlannerProgress(scheme=scheme, phase='beamforming', outer=0, inner=0, avg_rate=float('nan'),
                           penalty=0.0, max_constraint_violation=float('nan'), elapsed_s=elapsed_s,
                           message=message)


def final_progress(res: PlanResult, scheme: str, elapsed_s: float) -> PlannerProgress:
    """The last progress report of a published plan: phase 'done' when it passes its acceptance
    test, else 'failed' with :data:`INFEASIBLE_PLAN_PREFIX`; the violation is the largest of the
    relative gain shortfall (38c), the relative overspeed (38b) and the terminal error (38e) [m]."""
    c = res.constraints
    viol = max(0.0, -c.min_gain_margin_rel, c.max_speed / c.v_max - 1.0, c.terminal_error_m) if c else float('nan')
    if not res.success:
        return PlannerProgress(scheme=scheme, phase='failed', outer=res.nit, inner=0, avg_rate=res.avg_rate,
                               penalty=0.0, max_constraint_violation=viol, elapsed_s=elapsed_s, converged=False,
                               message=INFEASIBLE_PLAN_PREFIX + res.message)
    return PlannerProgress(scheme=scheme, phase='done', outer=res.nit, inner=0, avg_rate=res.avg_rate, penalty=0.0,
                           max_constraint_violation=viol, elapsed_s=elapsed_s, converged=res.status == 0,
                           message=f'plan published: {res.message}')
