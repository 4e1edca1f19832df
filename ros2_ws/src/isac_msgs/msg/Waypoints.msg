# A time-parametrised reference for the tracker, finely sampled (paper Fig. 5 trajectories).
std_msgs/Header header            # frame_id "map"
string scheme                     # "P0" / "P1" / "P2"
float64[] t                       # sample times, seconds from mission start (strictly increasing)
geometry_msgs/Point[] position    # p(t) [m] (z = altitude)
geometry_msgs/Vector3[] velocity  # p'(t) [m/s]
geometry_msgs/Vector3[] acceleration  # p''(t) [m/s^2], the vehicle's own part: a revision planned with an
                                      # estimated external acceleration a_ext (replan_disturbance) carries
                                      # p'' - a_ext (what the tracker inverts); p'' otherwise
geometry_msgs/Vector3[] attitude  # (roll zeta, pitch eta, yaw gamma) [rad]; zeros where the model has none
uint32 revision                   # plan revision: 0 the initial plan, r > 0 the r-th receding-horizon replan
uint32 first_slot                 # slot boundary (zero-based slot index) from which this revision is in force;
                                  # 0 for revision 0. A revision r > 0 covers slots first_slot .. P-1 only
                                  # (t from tau_first to T)
