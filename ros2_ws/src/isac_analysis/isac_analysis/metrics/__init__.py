"""Mission metrics from the arrays of a recorded mission (no ROS, no bag I/O).

Time convention (one place: :func:`time_alignment`)
    Header stamps of the mission nodes are **sim time**, and sim time ``T0`` (1.0 s by
    default: rclpy reads 0 as "unset") is the plan start. Plan quantities
    (``Waypoints.t``, ``SlotBeamforming.slot_start_s/slot_end_s``, ``FlightStatus.t``)
    are seconds from plan start. Every stamp is mapped to mission time
    ``t = stamp - T0``. ``T0`` is measured from the bag when possible: a FlightStatus
    carries both its stamp and its plan time ``t``, so ``T0 = stamp - t``; otherwise the
    default is used and a warning says so.

Index base: users and targets are numbered from 0 everywhere (metrics, figures, CSV).

Rates (each has exactly one definition; paper's R_ave = (1/T) integral over [0, T] of the
weighted sum rate (11))
    ``planned_avg_rate``: R_ave of the plan: rate (11) at every planned waypoint with the
    beams of the slot in force, trapezoid-integrated over the waypoint grid, divided by T.
    This is the series drawn as "planned" in ``user_rates`` (its mean is this number).
    Without beams in the bag: the duration-weighted mean of the per-slot rates (method
    ``slot_mean``).
    ``planned_slot_design_rate_avg``: duration-weighted mean of each slot's rate at the
    single position its beams were designed for (an optimistic design value).
    ``planner_avg_rate``: the R_ave the planner reported last on /isac/planner/status
    (its own integration grid; the console's number).
    ``actual_avg_rate``: what the users received in flight, trapezoid-integrated over mission
    time and divided by T.  With the ground truth ``isac/world/users`` in the bag (issue 26: users
    that move) it is recomputed here: rate (11) at every odometry sample, with the beams in force
    of its slot, at the users' TRUE positions at that time (isac_common.slot_world.truth_at;
    absent users 0) -- :func:`true_rate_series`; without it (older bags, a static world) it is
    ``/isac/comm/rates`` as the sensing monitor measured it (at the scenario's users).
    ``actual_rate_positions`` says which; ``monitor_avg_rate`` is the monitor's number in both.

Sensing: margin of target j = 10 log10(Theta_r,j / Theta_j^th) [dB], eq. (12) vs (22a);
the worst margin at time t is min_j of it. Planned margins are the gains (12) along the
planned waypoints with the slot's planned beams; a violation is "in the plan" when the
plan itself is below threshold at that time, a "flight" violation when the plan holds and
the flight does not.

Every field of the metrics dictionary is declared in :data:`FIELDS` with its unit (or as
dimensionless / text / index); docs/METRICS.md lists them.

Modules: ``fields`` (the catalogue), ``data`` (the arrays and the time convention), ``maths``,
``series`` (rates and margins over time), ``sections`` (:func:`compute`).
"""
from __future__ import annotations

from .data import DEFAULT_T0_S, MissionData, Series, mission_time, time_alignment
from .fields import FIELDS, SCHEMA_VERSION, ZERO_RATE, units_map
from .maths import interpolate_plan, intervals_below, slot_weighted_mean, time_below, to_dbm, trapezoid_average
from .sections import compute, scenario_digest
from .series import (FIG8_POINT, actual_margins, fig8_targets, planned_gain_series, planned_margins,
                     planned_rate_series, tracking_error, true_rate_series, violation_intervals)

__all__ = ['DEFAULT_T0_S', 'FIELDS', 'FIG8_POINT', 'MissionData', 'SCHEMA_VERSION', 'Series', 'ZERO_RATE',
           'actual_margins', 'compute', 'fig8_targets', 'interpolate_plan', 'intervals_below', 'mission_time',
           'planned_gain_series', 'planned_margins', 'planned_rate_series', 'scenario_digest',
           'slot_weighted_mean', 'time_alignment', 'time_below', 'to_dbm', 'tracking_error',
           'trapezoid_average', 'true_rate_series', 'units_map', 'violation_intervals']
