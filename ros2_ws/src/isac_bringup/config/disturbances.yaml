# Named disturbance profiles of the plant (uav_dynamics_sim.disturbances.Disturbances, applied by
# the plant node): `isac mission --disturbance NAME --seed N`, `isac study --disturbance NAME ...`.
# A profile sets every disturbance parameter of the plant; a key it leaves out takes the
# plant's default (off; gust correlation time 2 s). The seed is not part of a profile: it is
# the mission's --seed, so one profile x one seed is one reproducible flight.
#   wind_force_n      constant horizontal wind force (x, y) [N] (the vehicle of the scenario files: 3 kg)
#   gust_std_n        std of the Ornstein-Uhlenbeck gust force per axis [N]
#   gust_tau_s        gust correlation time [s]
#   odom_pos_std_m    white odometry position noise std [m]
#   odom_vel_std_mps  white odometry velocity noise std [m/s]
#   motor_tau_s       first-order lag of the applied controls [s]
profiles:
  calm:
    description: no disturbance (the paper's flights)
  breeze:
    description: light wind with gusts and odometry noise; the PID absorbs it
    wind_force_n: [3.0, 2.0]
    gust_std_n: 1.5
    gust_tau_s: 2.0
    odom_pos_std_m: 0.2
    odom_vel_std_mps: 0.1
  gusty:
    description: no mean wind, strong short gusts
    gust_std_n: 5.0
    gust_tau_s: 0.5
    odom_pos_std_m: 0.2
    odom_vel_std_mps: 0.1
  gale:
    description: strong wind, strong gusts, noisy odometry, 50 ms motor lag
    wind_force_n: [12.0, -9.0]
    gust_std_n: 5.0
    gust_tau_s: 2.0
    odom_pos_std_m: 0.5
    odom_vel_std_mps: 0.25
    motor_tau_s: 0.05
  storm:
    description: wind about 15 % above the gale's, stronger and faster gusts, clean odometry, no motor lag (more than a quick P2 plan leaves its rotors)
    wind_force_n: [14.0, -10.0]
    gust_std_n: 6.0
    gust_tau_s: 1.0
