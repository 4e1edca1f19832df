# Progress of Algorithm 1 (outer) and Algorithm 2/3 (inner). Published on /isac/planner/status.
std_msgs/Header header
string scheme                     # "P0" / "P1" / "P2"
string phase                      # "init" / "beamforming" / "trajectory" / "polish" / "publishing" / "done" / "failed";
                                  # "replanning" for one receding-horizon replan's outcome (fields below)
                                  # "rescue" for a rescue re-plan's trigger or outcome (isac_planner.rescue):
                                  # outer_iteration = the trigger's slot, replan_outcome 'triggered' /
                                  # 'adopted' / 'late' / 'failed' / 'infeasible' (message: the reason), the
                                  # counters below those of the rescues (failed includes infeasible)
                                  # "sensing_task" for one sensing-task decision (isac/sensing/add_task, remove_task):
                                  # outer_iteration = the task id, replan_outcome 'accepted' / 'refused' /
                                  # 'removed' / 'not_removed', replan_first_slot its first (or release) slot,
                                  # elapsed_s the answer's wall time, message the reason
                                  # "remainder" for a requested remainder re-plan (a user left or rejoined:
                                  # isac_planner.replan_session), laid out as "rescue" with replan_outcome
                                  # 'requested' for the request and the counters those of these re-plans
uint32 outer_iteration            # v in Algorithm 1
uint32 inner_iteration            # o in Algorithm 2 (penalty round) or SQP iteration
float64 avg_rate                  # R_ave [bits/s/Hz] of the current iterate
float64 penalty                   # mu, eq. (43)
float64 max_constraint_violation  # worst of speed [m/s], gain [W, relative], terminal [m]
float64 elapsed_s                 # wall time since planning started [s]
bool converged
string message                    # detail: which constraint failed, why an iterate was kept, ...
# Receding-horizon replanning (planner parameter replan: receding); zeros / '' while it is off
uint32 revision                   # plan revision in force as the planner published it (0 = the initial plan)
uint32 replan_first_slot          # first slot of the replan this status reports (valid when replan_outcome != '')
float64 replan_latency_s          # wall time of that replan, from its trigger to its outcome [s]
string replan_outcome             # 'adopted' (published in time) / 'late' (missed its slot boundary: dropped) /
                                  # 'failed' (the window problem had no acceptable solution: dropped) / '' (no replan)
uint32 replans_adopted            # counters since the flight started
uint32 replans_late
uint32 replans_failed
