# Progress of Algorithm 1 (outer) and Algorithm 2/3 (inner). Published on /isac/planner/status.
std_msgs/Header header
string scheme                     # "P0" / "P1" / "P2"
string phase                      # "initialising" / "beamforming" / "trajectory" / "publishing" / "done" / "failed"
uint32 outer_iteration            # v in Algorithm 1
uint32 inner_iteration            # o in Algorithm 2 (penalty round) or SQP iteration
float64 avg_rate                  # R_ave [bits/s/Hz] of the current iterate
float64 penalty                   # mu, eq. (43)
float64 max_constraint_violation  # worst of speed [m/s], gain [W, relative], terminal [m]
float64 elapsed_s                 # wall time since planning started [s]
bool converged
string message                    # detail: which constraint failed, why an iterate was kept, ...
