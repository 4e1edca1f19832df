# The mission scenario (paper Section II and IV, Table II). Published latched on /isac/scenario.
std_msgs/Header header            # stamp: when the planner published it; frame_id: "map" (ENU, metres)
string name                       # scenario name ("paper", "quick", or a file stem)
float64 altitude                  # z_u: flying height [m]
uint32 num_antennas               # N: elements of the vertical half-wavelength ULA
float64 p_max_w                   # P_max: transmit power budget [W], eq. (3)
float64 beta0                     # beta_0: channel power gain at 1 m [linear, not dB], eq. (4)
float64 noise_power_w             # sigma_m^2: noise power at every user [W]
float64 path_loss_exponent        # alpha, eq. (4) and (12)
float64 v_max                     # V_max: speed bound [m/s], eq. (22b)
geometry_msgs/Point[] users       # p_m: user positions [m] (z = 0)
float64[] user_weights            # rho_m: rate weights, one per user
geometry_msgs/Point[] targets     # o_j: sensing points [m] (z = 0)
float64[] gain_thresholds_w       # Theta_j^th: received beam-pattern gain thresholds [W], eq. (22a)
geometry_msgs/Point start         # p_I [m], eq. (22c)
geometry_msgs/Point goal          # p_F [m], eq. (22d)
float64 horizon_s                 # T [s]
uint32 num_slots                  # P: slots of the control parametrisation and of the beams
