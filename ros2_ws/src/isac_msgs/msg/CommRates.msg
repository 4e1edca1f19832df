# User rates (paper eq. 11) at the measured position with the beams in force.
std_msgs/Header header
geometry_msgs/Point uav_position  # [m]
float64[] user_rates              # R_m [bits/s/Hz]
float64 weighted_sum_rate         # sum_m rho_m R_m [bits/s/Hz]
uint32 slot
