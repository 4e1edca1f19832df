# Ground truth of the ground users (published on isac/world/users by the world node). Only
# measurement reads it (metrics, viewers, the sensing monitor's rates); planner and beamformer never do.
std_msgs/Header header                 # stamp: the sim time these positions hold at; frame_id "map"
uint32[] user_ids                      # zero-based indices into the scenario's users, one per entry
bool[] present                         # false: the user is out of the service at this time (churn)
geometry_msgs/Point[] positions        # true positions [m], z = 0
geometry_msgs/Vector3[] velocities     # true velocities [m/s], z = 0
