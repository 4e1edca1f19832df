# External force on the vehicle estimated from the measured state (odometry) and the applied control
# (uav_dynamics_sim.disturbance_observer: Kalman filter on the translational rows of (36)).
# Published by the planner on /uav/disturbance_estimate.
std_msgs/Header header                 # stamp: the odometry sample it includes (sim time); frame_id "map"
geometry_msgs/Vector3 force            # [N], world frame (ENU); z = 0: not estimated (horizontal-flight model)
float64[9] force_covariance            # row-major 3x3 [N^2] (x, y, z); the z row and column 0 except zz = -1 (unknown)
geometry_msgs/Vector3 acceleration     # force / vehicle mass [m/s^2] (what the replanner's model carries)
uint32 samples                         # odometry samples the filter has taken
