# Received beam-pattern gain at every target (paper eq. 12) with the beams in force.
std_msgs/Header header
geometry_msgs/Point uav_position  # measured position [m]
float64[] gains_w                 # Theta_{r,j} [W], one per target
float64[] thresholds_w            # Theta_j^th [W]
float64 min_margin_db             # min_j 10 log10(gains_w / thresholds_w) [dB]
bool violated                     # true if any gain is below its threshold
uint32 slot                       # slot whose beams are in force
# Sensing tasks added in flight (issue 26; isac/sensing/tasks): gains_w, thresholds_w, min_margin_db and
# violated above are task 0's (the scenario's targets), as before. The points of every other task of the
# task set in force at this sample's time (the newest set stamped at or before it) whose effective
# window contains that time follow here, task by task in the order of the task set and each
# task's points in its order; empty without such tasks (and absent from bags recorded before issue 26).
uint32[] task_ids                 # one per entry of task_gains_w: the task the point belongs to
float64[] task_gains_w            # Theta_r at the task's points [W], eq. (12)
float64[] task_thresholds_w       # the task's threshold [W]
