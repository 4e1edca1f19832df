# One ground user's position report as the UAV receives it (beyond the paper: users move).
# Written by the world node (isac_world) from the ground truth with the report model's latency,
# noise and dropout; the planner and the beamformer see users only through these reports.
uint32 user_id                         # m - 1: zero-based index into the scenario's users
bool present                           # false: the user has left the service (churn); position unset
builtin_interfaces/Time report_stamp   # when the user measured this position (sim time; older than receipt by the latency)
geometry_msgs/Point position           # reported position [m], map frame (ENU), z = 0
float64[4] covariance                  # row-major 2x2 (x, y) covariance of the report [m^2]
