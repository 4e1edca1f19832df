# Piecewise-constant control parametrisation (paper eq. 39): u(t) = values[n] on [slot_times[n], slot_times[n+1]).
std_msgs/Header header
string model                      # "3dof": (chi [rad], delta [rad]) eq. (13); "6dof": (u1, u2, u3) [rad^2/s^2] eq. (34); "none" (P0)
float64[] slot_times              # tau_0 .. tau_P [s] (P + 1 values, increasing, tau_0 = 0)
uint32 num_controls               # N_u: 2 (3dof), 3 (6dof), 0 (none)
float64[] values                  # vartheta: P x num_controls row-major
float64[] initial_state           # x_hat_0, eq. (38d): 3dof (x, y, vx, vy); 6dof state (33) (x, y, vx, vy, roll, pitch, yaw, roll rate, pitch rate, yaw rate)
float64 integration_step_s        # RK4 step the planner used [s]
uint32 revision                   # plan revision: 0 the initial plan, r > 0 the r-th receding-horizon replan
uint32 first_slot                 # slot boundary (zero-based slot index) from which this revision is in force;
                                  # 0 for revision 0. A revision r > 0 covers slots first_slot .. P-1 only
                                  # (slot_times tau_first .. tau_P, initial_state the predicted state at tau_first)
