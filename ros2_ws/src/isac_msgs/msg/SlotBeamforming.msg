# Beams of one slot (paper P2.2n): communication beams w_m and radar covariance G_d,
# in watts-scaled units of the paper (sum ||w_m||^2 + tr(G_d) <= P_max).
std_msgs/Header header            # stamp: publication time (sim time in flight); frame_id "map"
uint32 slot                       # n - 1: zero-based slot index
float64 slot_start_s              # tau_{n-1}: slot start, seconds from mission start
float64 slot_end_s                # tau_n: slot end, seconds from mission start
geometry_msgs/Point uav_position  # p[tau_n]: position the beams were solved for [m]
uint32 num_antennas               # N
uint32 num_users                  # M
float64[] w_real                  # Re(w): M x N row-major, row m is w_m [sqrt(W)]
float64[] w_imag                  # Im(w): M x N row-major
float64[] gd_real                 # Re(G_d): N x N row-major [W]
float64[] gd_imag                 # Im(G_d): N x N row-major
float64[] user_rates              # R_m: bits/s/Hz at uav_position, eq. (11)
float64 weighted_sum_rate         # sum_m rho_m R_m [bits/s/Hz]
float64[] target_gains_w          # Theta_{r,j}: received beam-pattern gain per target [W], eq. (12)
float64 power_w                   # sum ||w_m||^2 + tr(G_d) [W]
uint32 sca_iterations             # SCA iterations of (P2.5)^(k) used
float64 solve_time_s              # wall time of this slot's solve [s]
string status                     # "optimal" / "infeasible" / "error" / "planned" (copied from a plan)
string message                    # human-readable detail (why infeasible, achievable ratio, ...)
uint32 revision                   # plan revision these beams belong to ("planned" beams; 0 otherwise)
