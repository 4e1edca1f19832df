"""The beamformer node's parameters (names, defaults, descriptions: one home) and their checks at
start (:meth:`BeamformerConfig.from_params`).  No rclpy: the node declares :func:`parameters` with
isac_common.node_runtime.declare."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from isac_beamformer.request_queue import MAX_CONCURRENT, check_service_limits
from isac_common.limits import Limits
from isac_common.params import Param
from isac_common.scenario import Scenario, load_scenario
from isac_common.user_prediction import DEFAULT_ACCEL_PSD, DEFAULT_INITIAL_SPEED_STD, UserPredictor

BEAM_MODES = ('planned', 'online')

_PARAMETERS = (
    Param('scenario', 'paper', 'shipped scenario name (paper, quick) or path to a scenario YAML', read_only=True),
    Param('beam_mode', 'planned', 'beams in force in flight: planned (the plan, as in the paper) or online '
                                  '(re-solved at each slot start for the predicted slot path)'),
    Param('online_beam_position', 'slot', 'online mode: slot (beams over the slot path predicted from the measured '
                                          'state and the plan\'s control, gains (12) at every point) or start (the '
                                          'measured point only)'),
    Param('workers', 2, 'processes used for a multi-position service request'),
    Param('sca_tolerance', 1e-4, 'SCA stop: relative change of the true weighted sum rate'),
    Param('max_sca_iterations', 60, 'cap on SCA iterations per slot'),
    Param('max_slot_sca_iterations', 12, 'cap on SCA iterations of a slot path (slot-integrated beams); a warm start '
                                         'resumes'),
    Param('max_request_s', 900.0, 'limit: wall seconds one service request may run; checked between slot chunks, '
                                  'then the request gets an error response and its workers are stopped', read_only=True),
    Param('max_concurrent_requests', 2, f'limit: service requests solved at once (1..{MAX_CONCURRENT}); more wait in '
                                        'the queue (max_queued_requests)', read_only=True),
    Param('max_queued_requests', 8, 'limit: service requests waiting (FIFO, in order of arrival) for a solver; one more '
                                    'is answered "busy" at once', read_only=True, int_range=(0, 1024)),
    Param('max_queue_wait_s', 600.0, 'limit: seconds a request may wait in the queue; then it is answered "busy" with '
                                     'the wait it had', read_only=True),
    Param('allow_scenario_override', True, 'accept a scenario inside a service request (within the limits)',
          read_only=True),
    Param('user_accel_psd', DEFAULT_ACCEL_PSD, 'online beams: white-acceleration spectral density q [m^2/s^3] per axis '
                                               'of the users\' constant-velocity Kalman filters '
                                               '(isac_common.user_prediction)', read_only=True),
    Param('user_initial_speed_std', DEFAULT_INITIAL_SPEED_STD, 'online beams: prior std [m/s] of each velocity '
                                                               'component of a new user track', read_only=True),
)


def parameters() -> tuple[Param, ...]:
    """The beamformer node's parameters, in declaration order."""
    return _PARAMETERS


@dataclass(frozen=True)
class BeamformerConfig:
    """What the node is started with, checked (InputError / ValueError naming the bad value)."""
    scenario: Scenario
    max_request_s: float
    concurrent: int
    queued: int
    max_wait_s: float
    users: UserPredictor

    @classmethod
    def from_params(cls, pv: Callable[[str], Any], limits: Limits) -> 'BeamformerConfig':
        scenario = load_scenario(pv('scenario'), limits=limits)
        max_request_s = float(pv('max_request_s'))
        concurrent, queued = int(pv('max_concurrent_requests')), int(pv('max_queued_requests'))
        max_wait_s = float(pv('max_queue_wait_s'))
        check_service_limits(concurrent, queued, max_wait_s, max_request_s)
        users = UserPredictor(scenario.num_users, accel_psd=float(pv('user_accel_psd')),
                              initial_speed_std=float(pv('user_initial_speed_std')))
        check_beam_mode(pv('beam_mode'))
        return cls(scenario, max_request_s, concurrent, queued, max_wait_s, users)


def check_beam_mode(mode: str) -> None:
    """ValueError unless ``mode`` is one of :data:`BEAM_MODES`."""
    if mode not in BEAM_MODES:
        raise ValueError(f"beam_mode must be 'planned' or 'online', not {mode!r}")
