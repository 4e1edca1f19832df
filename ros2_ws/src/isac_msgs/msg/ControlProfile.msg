# Piecewise-constant control parametrisation (paper eq. 39): u(t) = values[n] on [slot_times[n], slot_times[n+1]).
std_msgs/Header header
string model                      # "3dof": (chi [rad], delta [rad]) eq. (13); "6dof": (u1, u2, u3) [rad^2/s^2] eq. (34); "none" (P0)
float64[] slot_times              # tau_0 .. tau_P [s] (P + 1 values, increasing, tau_0 = 0)
uint32 num_controls               # N_u: 2 (3dof), 3 (6dof), 0 (none)
float64[] values                  # vartheta: P x num_controls row-major
float64[] initial_state           # x_hat_0, eq. (38d): 3dof (x, y, vx, vy); 6dof state (33) (x, y, vx, vy, roll, pitch, yaw, roll rate, pitch rate, yaw rate)
float64 integration_step_s        # RK4 step the planner used [s]
