# Control applied to the plant at this instant.
std_msgs/Header header
string model                      # "6dof": (u1, u2, u3) [rad^2/s^2] eq. (34); "3dof": (chi, delta) [rad]
float64[] values
float64[] rotor_speeds_squared    # xi_i^2 recovered from u and the lift (20) [rad^2/s^2] (6dof only)
bool saturated                    # a component was clipped at U_max
