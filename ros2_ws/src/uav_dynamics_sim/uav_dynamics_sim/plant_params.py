"""The plant node's parameters (names, defaults, descriptions: one home; the tracker.* gains come
from TrackerGains) and their checks at start (:meth:`PlantConfig.from_params`).  No rclpy: the node
declares :func:`parameters` with isac_common.node_runtime.declare.  Every parameter is read-only but
``real_time_factor`` (applies to a running flight, :func:`real_time_factor_error`)."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from isac_common.limits import Limits
from isac_common.params import Param, read_only
from isac_common.scenario import Scenario, load_scenario
from isac_common.vehicle import VehicleParams
from uav_dynamics_sim.controller import TrackerGains
from uav_dynamics_sim.disturbances import Disturbances
from uav_dynamics_sim.plant import PlantSimulator


def _ro(name: str, default: Any, text: str) -> Param:
    return Param(name, default, text, read_only=True)


def parameters() -> tuple[Param, ...]:
    """The plant's parameters, in declaration order."""
    return (
        _ro('scenario', 'paper', 'scenario name or YAML (vehicle, altitude, goal)'),
        Param('real_time_factor', 2.0,
              'sim seconds per wall second (0: as fast as possible); applies to a running flight'),
        _ro('control_rate_hz', 100.0, 'controller rate [Hz], command held in between'),
        _ro('physics_rate_hz', 1000.0, 'RK4 rate of the vehicle physics [Hz]'),
        _ro('rotor_saturation', True, 'clamp every rotor to [0, xi_max^2]'),
        _ro('odometry_decimation', 1, 'publish odometry every n-th control period'),
        _ro('lock_step', True, 'enter each slot only once its beams are published'),
        _ro('lock_step_timeout_s', 120.0, 'wall s to wait for a slot\'s beams'),
        _ro('profile_wait_s', 10.0, 'wall s to wait for the plan\'s control profile'),
        _ro('use_feedforward', True, 'fly a 6-DoF control profile as feed-forward'),
        _ro('follow_revisions', True, 'adopt plan revisions (receding-horizon replans) at their slot boundary; '
                                      'false: fly the initial plan only (an open-loop reference flight)'),
        _ro('wind_force_n', [0.0, 0.0], 'constant wind force (x, y) [N]'),
        _ro('gust_std_n', 0.0, 'gust force std [N] (Ornstein-Uhlenbeck)'),
        _ro('gust_tau_s', 2.0, 'gust correlation time [s]'),
        _ro('odom_pos_std_m', 0.0, 'odometry position noise std [m]'),
        _ro('odom_vel_std_mps', 0.0, 'odometry velocity noise std [m/s]'),
        _ro('motor_tau_s', 0.0, 'first-order motor lag time constant [s]'),
        _ro('seed', 0, 'seed of the disturbances'),
        *read_only(TrackerGains.parameters()),    # tracker.*: one home, TrackerGains
    )


@dataclass(frozen=True)
class PlantConfig:
    """What the plant is started with, checked (ScenarioError / OSError / ValueError naming the bad value)."""
    scenario: Scenario
    params: VehicleParams
    disturbances: Disturbances
    gains: TrackerGains

    @classmethod
    def from_params(cls, pv: Callable[[str], Any], limits: Limits) -> 'PlantConfig':
        scenario = load_scenario(pv('scenario'), limits=limits)
        params = scenario.vehicle_params()
        disturbances = Disturbances.from_params(pv)
        gains = TrackerGains.from_params(pv, float(pv('control_rate_hz')))
        PlantSimulator(np.zeros(10), params, None, physics_rate_hz=float(pv('physics_rate_hz')))   # rates checked
        return cls(scenario, params, disturbances, gains)


def real_time_factor_error(value: Any) -> str:
    """'' if ``value`` is a valid real_time_factor (a float >= 0), else why not."""
    if not isinstance(value, float) or not value >= 0.0:
        return 'real_time_factor must be a float >= 0'
    return ''
