"""The metrics catalogue: every field of metrics.json with its unit and meaning (docs/METRICS.md lists
them), and the layout version."""
from __future__ import annotations

from ..verdict import fields as verdict_fields


SCHEMA_VERSION = 2
ZERO_RATE = 1e-6  # bits/s/Hz: a user below this average rate is reported as a zero-rate user


# --------------------------------------------------------------------------- field catalogue
# dotted path -> (unit, meaning). Units: a physical unit, 'dB', 'dBm', '1' (dimensionless),
# 'count', 'index' (0-based), 'text', 'bool', 'path', 'sha256'. ``a[]`` is every element of
# list ``a``, ``a.*`` every key of mapping ``a``.
FIELDS: dict[str, tuple[str, str]] = {
    'schema_version': ('1', 'layout version of this file'),
    'index_base': ('1', 'first index of users and targets (0)'),
    'scheme': ('text', 'planning scheme (P0, P1, P2)'),
    'scenario': ('text', 'scenario name'),
    'horizon_s': ('s', 'mission horizon T'),
    'theta_th_w': ('W', 'gain threshold Theta_th of every target (a list if they differ)'),
    'theta_th_dbm': ('dBm', 'the same in dBm'),
    'gain_thresholds_w': ('W', 'per-target thresholds Theta_j^th'),
    'time_alignment.plan_start_sim_time_s': ('s', 'sim time of plan start T0'),
    'time_alignment.source': ('text', 'how T0 was found'),
    'time_alignment.note': ('text', 'mission time = header stamp - T0'),
    'planned_avg_rate': ('bits/s/Hz', 'R_ave of the plan along the planned waypoints (the planned rate)'),
    'planned_avg_rate_method': ('text', 'along_plan, or slot_mean without beams in the bag'),
    'planned_slot_design_rate_avg': ('bits/s/Hz', 'duration-weighted mean of the slots\' design-point rates'),
    'planner_avg_rate': ('bits/s/Hz', 'last R_ave reported by the planner (its own grid)'),
    'actual_avg_rate': ('bits/s/Hz', 'R_ave received in flight, at the true user positions when recorded '
                        '(see actual_rate_positions)'),
    'actual_rate_positions': ('text', 'where actual rates are taken: true (isac/world/users, recomputed) or '
                              'scenario (/isac/comm/rates)'),
    'monitor_avg_rate': ('bits/s/Hz', 'R_ave of /isac/comm/rates (the sensing monitor\'s own measurement)'),
    'actual_user_avg_rates': ('bits/s/Hz', 'per-user time-average rate in flight, user 0 first'),
    'planned_user_avg_rates': ('bits/s/Hz', 'per-user time-average rate along the plan, user 0 first'),
    'zero_rate_users': ('index', f'users whose actual average rate is below {ZERO_RATE:g} bits/s/Hz'),
    'targets[].index': ('index', 'target index'),
    'targets[].position': ('m', 'target position (x, y, z)'),
    'targets[].threshold_w': ('W', 'threshold of this target'),
    'targets[].min_gain_w': ('W', 'lowest received gain in flight'),
    'targets[].min_margin_db': ('dB', 'lowest margin in flight'),
    'targets[].min_margin_time_s': ('s', 'mission time of that lowest margin'),
    'targets[].time_below_threshold_s': ('s', 'time this target is below threshold in flight'),
    'targets[].planned_min_margin_db': ('dB', 'lowest margin along the plan'),
    'min_gain_margin_db': ('dB', 'lowest margin over all targets and the flight (= worst_target.margin_db)'),
    'worst_target.index': ('index', 'target with the lowest margin in flight'),
    'worst_target.time_s': ('s', 'mission time of that margin'),
    'worst_target.margin_db': ('dB', 'the lowest margin in flight'),
    'worst_target.position': ('m', 'its position'),
    'time_below_threshold_s': ('s', 'time at least one target is below threshold (union over targets)'),
    'time_below_threshold_target_sum_s': ('s', 'sum over targets of their times below threshold (>= the union)'),
    'violation_intervals[].start_s': ('s', 'start of a flight interval with a target below threshold'),
    'violation_intervals[].end_s': ('s', 'its end'),
    'violation_intervals[].targets': ('index', 'targets below threshold in it'),
    'violation_intervals[].min_margin_db': ('dB', 'lowest margin in it'),
    'violation_intervals[].in_plan': ('bool', 'the plan itself is below threshold somewhere in it'),
    'planned_min_margin_db': ('dB', 'lowest margin along the plan'),
    'planned_margin_method': ('text', 'along_plan, or slot_design without beams in the bag'),
    'planned_worst_target.index': ('index', 'target with the lowest planned margin'),
    'planned_worst_target.time_s': ('s', 'plan time of that margin'),
    'planned_worst_target.margin_db': ('dB', 'the lowest planned margin'),
    'planned_time_below_threshold_s': ('s', 'time the plan itself has a target below threshold'),
    'violation_split.in_plan_s': ('s', 'flight time below threshold where the plan is below too (plan violation)'),
    'violation_split.flight_only_s': ('s', 'flight time below threshold where the plan holds (flight violation)'),
    'fig8_point_m': ('m', 'the paper\'s Fig. 8 point (500, 600)'),
    'fig8_target': ('index', 'target nearest the Fig. 8 point (lowest index on a tie)'),
    'fig8_tied_targets': ('index', 'every target at that same distance'),
    'flight_state': ('text', 'last /uav/flight_status state'),
    'final_position_error_m': ('m', 'distance to the goal reported by the plant at completion'),
    'final_position_error_odometry_m': ('m', 'distance of the last odometry sample to the goal'),
    'saturation_time_s': ('s', 'flight time with at least one rotor clamped to [0, xi_max^2] (plant, 1 kHz)'),
    'rotor_saturation_time_s': ('s', 'the same per rotor 1..4'),
    'tracking_rms_error_m': ('m', 'RMS horizontal distance actual - planned'),
    'tracking_max_error_m': ('m', 'largest horizontal distance actual - planned'),
    'tracking_samples': ('count', 'odometry samples inside the plan\'s time span'),
    'max_speed_mps': ('m/s', 'largest horizontal speed in flight'),
    'v_max_mps': ('m/s', 'speed bound V_max of the scenario'),
    'replan.enabled': ('bool', 'the planner replanned (receding horizon; isac mission --online)'),
    'replan.adopted': ('count', 'replans published in time (PlannerStatus replan_outcome adopted)'),
    'replan.late': ('count', 'replans that missed their slot boundary: dropped, the plan in force stayed'),
    'replan.failed': ('count', 'replans without an acceptable window plan: dropped'),
    'replan.latency_median_s': ('s', 'median wall time of one replan (trigger to outcome), every outcome'),
    'replan.latency_p95_s': ('s', '95th percentile of that latency'),
    'replan.latency_max_s': ('s', 'largest replan latency'),
    'replan.plant_adopted': ('count', 'plan revisions the plant switched to at their slot boundary'),
    'replan.plant_refused': ('count', 'plan revisions the plant refused (arrived after their boundary)'),
    'rescue.triggered': ('count', 'rescue triggers: a saturating or diverging flight (PlannerStatus phase rescue)'),
    'rescue.adopted': ('count', 'rescue re-plans of the remainder published for their boundary'),
    'rescue.late': ('count', 'rescue re-plans that missed every boundary within two slots of their trigger'),
    'rescue.failed': ('count', 'rescue re-plans without an acceptable remainder plan (capped iterations) or with an error'),
    'rescue.infeasible': ('count', 'rescues whose goal p_F was unreachable in the time left (farther than V_max x time left)'),
    'rescue.infeasible_reasons': ('text', 'the planner\'s reason of each infeasible rescue'),
    'rescue.adoption_slots': ('count', 'per adopted rescue: its first slot minus the trigger\'s slot (1: the next '
                              'boundary; at most 2)'),
    'rescue.latency_max_s': ('s', 'largest wall time of a rescue, trigger to outcome'),
    'sensing_tasks.tasks': ('text', 'one record per sensing task the recorded task sets held (fields below; empty: '
                            'no task set in the bag)'),
    'sensing_tasks.refused': ('text', 'one record per refused add request (fields below; empty: none)'),
    'sensing_tasks.tasks[].task_id': ('index', 'sensing task id (0: the scenario\'s targets)'),
    'sensing_tasks.tasks[].description': ('text', 'how it was given (rectangle and grid, or points)'),
    'sensing_tasks.tasks[].num_points': ('count', 'its sensing points'),
    'sensing_tasks.tasks[].threshold_dbm': ('dBm', 'its threshold'),
    'sensing_tasks.tasks[].request_s': ('s', 'plan time it was requested (0 for task 0)'),
    'sensing_tasks.tasks[].window_s': ('s', 'its effective window [max(start, request + 2 slots), end], cut at '
                                       'its removal (then open at that end)'),
    'sensing_tasks.tasks[].removed_s': ('s', 'mission time the task set first lacked it (null: never removed)'),
    'sensing_tasks.tasks[].coverage': ('1', 'fraction of the odometry samples of its window (uniform in sim time) '
                                       'with the gain (12) >= threshold at every point, recomputed from the '
                                       'recorded beams in force and odometry'),
    'sensing_tasks.tasks[].samples': ('count', 'odometry samples in its window'),
    'sensing_tasks.tasks[].min_margin_db': ('dB', 'lowest margin over its points and window'),
    'sensing_tasks.tasks[].first_covered_slot': ('index', 'first slot from its request on whose window samples '
                                                 'are all covered (null: none)'),
    'sensing_tasks.tasks[].time_to_first_covered_s': ('s', 'from the request to the start of that slot\'s part of '
                                                      'the window'),
    'sensing_tasks.refused[].task_id': ('index', 'id of a refused add request'),
    'sensing_tasks.refused[].time_s': ('s', 'mission time of the refusal'),
    'sensing_tasks.refused[].reason': ('text', 'the planner\'s one-line reason'),
    'sensing_tasks.answer_time_max_s': ('s', 'largest wall time of an add-task answer (PlannerStatus elapsed_s)'),
    'remainder.requested': ('count', 'remainder re-plans requested: the user set changed (a user left or rejoined '
                                     'in the reports; PlannerStatus phase remainder)'),
    'remainder.adopted': ('count', 'requested remainder re-plans published for their boundary'),
    'remainder.late': ('count', 'requested remainder re-plans that missed every boundary within two slots of the '
                                'request'),
    'remainder.failed': ('count', 'requested remainder re-plans without an acceptable plan or with an error'),
    'remainder.infeasible': ('count', 'requested remainder re-plans whose goal p_F was unreachable in the time left'),
    'remainder.reasons': ('text', 'the reason of each request (who left, who rejoined)'),
    'remainder.latency_max_s': ('s', 'largest wall time of a requested remainder re-plan, request to outcome'),
    'planning_wall_time_s': ('s', 'planner wall time until the plan was published (PlannerStatus.elapsed_s)'),
    'flight_wall_time_s': ('s', 'wall time from first to last odometry sample (bag receive times)'),
    'wall_time_sources.*': ('text', 'where each wall time comes from'),
    'provenance.flown_commit': ('text', 'source commit of the code that flew (the bag\'s provenance record; null: none)'),
    'provenance.flown_dirty': ('bool', 'tracked files of the flying tree differed from that commit'),
    'provenance.analysed_commit': ('text', 'source commit of the analysing code (isac analyze)'),
    'provenance.analysed_dirty': ('bool', 'tracked files of the analysing tree differed from that commit'),
    'provenance.analysed_diff_sha256': ('sha256', 'digest of the analysing tree\'s uncommitted changes (git diff HEAD)'),
    'provenance.code_differs': ('bool', 'analysing code is not the code that flew (other commit, or other uncommitted '
                                'changes: diff digests differ; a warning says how); null: unknown'),
    'provenance.recorded.*': ('text', 'the bag\'s provenance record isac.provenance (isac_analysis.provenance)'),
    'provenance.scenario_sha256': ('sha256', 'digest of the recorded /isac/scenario message content'),
    'provenance.params_sha256': ('sha256', 'digest of the run\'s params.yaml (all node parameters)'),
    'provenance.params_file': ('path', 'that params.yaml'),
    'provenance.seed': ('1', 'seed of the plant disturbances'),
    'provenance.beam_mode': ('text', 'beams in force in flight: planned or online'),
    **verdict_fields(),   # `verdict.*`: the flight judged against its bounds (isac_analysis.verdict)
    'plan_feasible': ('bool', 'the flown plan passed the planner\'s acceptance test (false: planner phase failed, '
                      'flown with --fly-infeasible; null: no final planner status)'),
    'provenance.planner.phase': ('text', 'last planner phase (done, failed, ...)'),
    'provenance.planner.converged': ('bool', 'the planner reported convergence'),
    'provenance.planner.message': ('text', 'the planner\'s last status message (warnings included)'),
    'provenance.planner.outer_iterations': ('count', 'outer iterations of Algorithm 1'),
    'provenance.planner.max_constraint_violation': ('1', 'planner\'s worst scaled constraint violation'),
    'provenance.analysed_at_utc': ('text', 'ISO 8601 time of the analysis'),
    'message_counts.*': ('count', 'messages per recorded topic'),
    'bag': ('path', 'the analysed bag'),
    'figures': ('path', 'PNG figures (each with .pdf and .svg next to it)'),
    'data_files': ('path', 'CSV files of every plotted series'),
    'warnings': ('text', 'what the bag lacks or what to look at'),
    'units': ('text', 'this catalogue: field path -> unit'),
}


def units_map() -> dict[str, str]:
    """Field path -> unit, as written into metrics.json."""
    return {k: u for k, (u, _) in FIELDS.items()}
