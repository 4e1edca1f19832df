"""The planner node's parameters (names, defaults, descriptions: one home; the replan_* and rescue_*
ones come from ReplanSettings / RescueSettings, the Algorithm 1 defaults from PlannerOptions) and
their checks at start (:meth:`PlannerConfig.from_params`).  No rclpy: the node declares
:func:`parameters` with isac_common.node_runtime.declare."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Optional

from isac_common.limits import Limits
from isac_common.params import Param, read_only
from isac_common.scenario import Scenario, load_scenario
from isac_common.user_prediction import DEFAULT_ACCEL_PSD, DEFAULT_INITIAL_SPEED_STD, UserPredictor
from isac_planner import schemes
from isac_planner.options import PlannerOptions
from isac_planner.replan_session import ReplanSettings, check_planner_config
from isac_planner.rescue import RescueSettings
from uav_dynamics_sim.disturbance_observer import DEFAULTS as OBSERVER_DEFAULTS, ObserverSettings


def parameters() -> tuple[Param, ...]:
    """The planner's parameters, in declaration order (the scheme names: the registry's now)."""
    _o = PlannerOptions()      # node defaults = the library's defaults (one home)
    _ob = OBSERVER_DEFAULTS
    return (
        Param('scenario', 'paper', 'scenario name or YAML path', read_only=True),
        Param('scheme', schemes.DEFAULT_SCHEME,
              f'the Algorithm 1 scheme, a plugin of entry point group {schemes.GROUP}: {", ".join(schemes.names())}'),
        Param('autostart', True, 'plan once on start'),
        Param('use_beamformer_service', True, 'beams from /isac_beamformer/solve (else the library in-process)'),
        Param('service_timeout_s', 60.0, 'wait this long for the beamformer service before failing'),
        Param('await_status_readers', '',
              'comma-separated node names (this namespace) whose readers of isac/planner/status must be '
              'matched before the planner serves or publishes (the mission: its recorder and watcher); '
              'waits at most service_timeout_s, then warns and goes on', read_only=True),
        Param('call_timeout_s', 900.0, 'deadline of one beamforming step through the service, "busy" retries included'),
        Param('max_outer_iterations', _o.max_outer_iterations, 'cap on Algorithm 1 iterations'),
        Param('rel_gain_tol', float(_o.rel_gain_tol), 'Algorithm 1 stop: relative R_ave gain below this'),
        Param('abs_gain_tol', 0.0, "Algorithm 1 stop on the absolute gain (the paper's 0.5); 0 = off"),
        Param('sqp_maxiter', _o.sqp_maxiter, 'SLSQP iterations per Algorithm 3 call'),
        Param('beam_position', _o.beam_position,
              "slot beams designed at: slot (the slot's whole RK4 grid, gains at every point), "
              "start (p(tau_n-1), the paper), mid or end"),
        Param('gain_margin', float(_o.gain_margin),
              'relative sensing margin planned (trajectory and beams): Theta_r >= (1 + m) Theta_th; '
              'acceptance still asks Theta_th (isac mission --online: 0.12)'),
        Param('plan_rotor_fraction', float(_o.plan_rotor_fraction),
              'authority headroom: the plan keeps every rotor at xi_i^2 <= this x xi_max^2 (P2; '
              'P1: the attack angle\'s thrust); acceptance checks the physical xi_max^2 (1: no headroom)'),
        Param('plan_max_tilt_deg', float(_o.plan_max_tilt_deg),
              'authority headroom: the plan keeps the tilt (P2) / attack angle chi (P1) below this '
              '[deg]; acceptance checks the physical envelope (90: no headroom)'),
        Param('workers', _o.beamform_workers, 'beamforming processes (in-process mode, use_beamformer_service false)'),
        Param('replan', 'off', 'off (the paper: fly the plan) or receding (replan from the measured state every '
                               'replan_every_slots slot boundaries; P1/P2)', read_only=True),
        *read_only(ReplanSettings.parameters()),     # replan_*: one home, replan_session
        *read_only(RescueSettings.parameters()),     # rescue_*: one home, rescue
        Param('plan_with_reports', True,
              'replan receding: windows and remainders for the users predicted from their reports on '
              'isac/users, a remainder re-plan when one leaves or rejoins; false: the scenario\'s users',
              read_only=True),
        # the beamformer's names and defaults (one home: isac_common.user_prediction)
        Param('user_accel_psd', DEFAULT_ACCEL_PSD,
              'planned users: white-acceleration spectral density q [m^2/s^3] per axis of the users\' '
              'constant-velocity Kalman filters (isac_common.user_prediction), as the beamformer\'s', read_only=True),
        Param('user_initial_speed_std', DEFAULT_INITIAL_SPEED_STD,
              'planned users: prior std [m/s] of each velocity component of a new user track', read_only=True),
        Param('observer_publish_every', 10, 'publish the disturbance estimate every n-th odometry sample (0: never)',
              read_only=True),
        Param('observer_force_rate_std_n', _ob.force_rate_std_n,
              'disturbance observer: random-walk intensity of the force [N/sqrt(s)]', read_only=True),
        Param('observer_velocity_std_mps', _ob.velocity_std_mps,
              'disturbance observer: odometry velocity noise std [m/s]', read_only=True),
        Param('observer_accel_std_mps2', _ob.accel_std_mps2,
              "disturbance observer: white model error of the vehicle's own acceleration [m/s^2]", read_only=True),
        Param('plan_cache_dir', '', "a plan cache (isac_planner.plan_cache): an accepted plan for the same key is read "
                                    "back instead of planned; '' off", read_only=True),
        Param('plan_cache_key', '', 'the key of this plan (the mission computes it from the scenario, the planner and '
                                    "beamformer parameters and the planning code); '' off", read_only=True),
        Param('task_check_budget_s', 1.0,
              'sensing-task requests: wall seconds of solver time the plan check may spend '
              '(the answer is due within 2 s; slots left unverified are named in the answer)', read_only=True),
    )


@dataclass(frozen=True)
class PlannerConfig:
    """What the planner is started with, checked (InputError / ValueError naming the bad value)."""
    scenario: Scenario
    replan_mode: str
    settings: ReplanSettings
    rescue: RescueSettings
    observer: ObserverSettings
    observer_every: int
    users: Optional[UserPredictor]     # None: plan for the scenario's users (plan_with_reports false)

    @classmethod
    def from_params(cls, pv: Callable[[str], Any], limits: Limits) -> 'PlannerConfig':
        scenario = load_scenario(pv('scenario'), limits=limits)
        replan_mode = str(pv('replan'))
        settings = ReplanSettings.from_params(pv)
        check_planner_config(pv('scheme'), replan_mode, settings)
        rescue = RescueSettings.from_params(pv)
        PlannerOptions.from_params(pv).envelope(scenario.vehicle_params())      # bad headroom: refused at start
        observer = ObserverSettings(force_rate_std_n=float(pv('observer_force_rate_std_n')),
                                    velocity_std_mps=float(pv('observer_velocity_std_mps')),
                                    accel_std_mps2=float(pv('observer_accel_std_mps2')))
        observer_every = int(pv('observer_publish_every'))
        if observer_every < 0:
            raise ValueError('observer_publish_every must be >= 0')
        users = (UserPredictor(scenario.num_users, accel_psd=float(pv('user_accel_psd')),
                               initial_speed_std=float(pv('user_initial_speed_std')))
                 if bool(pv('plan_with_reports')) else None)
        return cls(scenario, replan_mode, settings, rescue, observer, observer_every, users)
