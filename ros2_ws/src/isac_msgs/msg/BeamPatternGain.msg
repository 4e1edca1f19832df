# Received beam-pattern gain at every target (paper eq. 12) with the beams in force.
std_msgs/Header header
geometry_msgs/Point uav_position  # measured position [m]
float64[] gains_w                 # Theta_{r,j} [W], one per target
float64[] thresholds_w            # Theta_j^th [W]
float64 min_margin_db             # min_j 10 log10(gains_w / thresholds_w) [dB]
bool violated                     # true if any gain is below its threshold
uint32 slot                       # slot whose beams are in force
