# Default ROS parameters of every mission (`isac mission`): the one mission config.
# Layout: node_name: ros__parameters: {...}. `isac mission --scheme S` sets planner.scheme;
# `isac mission --params FILE` merges a file of the same layout over this one; unknown nodes or
# keys and wrong types are refused. Each node's own declared defaults equal these values
# (tests/test_architecture.py::test_node_defaults_equal_the_mission_config reads them from the source).
# `isac_mission` is no node's: the entry script's own section (its flight verdict's bounds), read
# by `isac mission` and `isac analyze`.
planner:
  ros__parameters:
    scheme: P2                    # P0 (model-free [15]), P1 (3-DoF, eq. 13), P2 (6-DoF, eq. 36); --scheme sets it
    use_beamformer_service: true  # per-slot beams from /isac_beamformer/solve
    service_timeout_s: 60.0
    call_timeout_s: 900.0
    max_outer_iterations: 6       # Algorithm 1 cap
    rel_gain_tol: 0.001           # Algorithm 1 stop: relative R_ave gain
    abs_gain_tol: 0.0             # the paper's absolute Gamma^th = 0.5 when > 0
    sqp_maxiter: 60               # SLSQP iterations per Algorithm 3 call
    beam_position: slot           # slot beams over the whole slot grid (slot), or at: start (the paper), mid, end
    gain_margin: 0.002            # planned sensing margin: Theta_r >= (1 + m) Theta_th (acceptance: Theta_th); --online: 0.12
    plan_rotor_fraction: 0.8      # authority headroom: planned xi_i^2 <= 0.8 xi_max^2 (acceptance: xi_max^2); 1: none
    plan_max_tilt_deg: 50.0       # authority headroom: planned tilt (P2) / attack angle (P1) [deg]; 90: none
    replan: 'off'                 # off (the paper: fly the plan) or receding (replan from odometry; --online)
    replan_every_slots: 1         # replan at every K-th slot boundary
    replan_horizon_slots: 10      # window H of a replan [slots]
    replan_min_window_slots: 3    # no replan once fewer slots remain after the boundary
    replan_prediction: tracking   # next-boundary state: tracking (plan in force + present tracking error) or model
    replan_sqp_maxiter: 10        # SLSQP iterations of one replan
    replan_deadline_margin_s: 0.05  # publish a replan only this long (plan time) before its boundary, else drop
    replan_extra_delay_s: 0.0     # TEST PARAMETER: a replan held until this much plan time has passed (forces late ones)
    replan_delay_attempt: 0       # TEST PARAMETER: ... only to the n-th replan attempt (0: every replan)
    rescue_mode: auto             # replan receding: re-plan the remainder on a saturating / diverging flight: on, off, auto (P1 only)
    rescue_tracking_error_m: 3.0  # trigger: measured position this far from the plan in force [m] (storm worst 1.1 m)
    rescue_saturation_s: 0.25     # trigger: a rotor clamped this long within the last rescue_window_s [s]
    rescue_window_s: 0.5          # sliding window of the saturation trigger [s]
    rescue_holdoff_slots: 1       # no new trigger until this many slots after a rescue's boundary
    plan_with_reports: true       # replan receding: plan for the users predicted from isac/users (false: the scenario's)
    user_accel_psd: 0.3           # the users' Kalman filters, as isac_beamformer's (isac_common.user_prediction)
    user_initial_speed_std: 10.0  # ... prior std [m/s] of a new user track's velocity components
    observer_publish_every: 10    # /uav/disturbance_estimate every n-th odometry sample (10 Hz; 0: never)
    observer_force_rate_std_n: 6.0  # disturbance observer: random-walk intensity of the force [N/sqrt(s)]
    observer_velocity_std_mps: 0.25  # ... odometry velocity noise std [m/s] (the gale's)
    observer_accel_std_mps2: 0.05   # ... white model error of the vehicle's own acceleration [m/s^2]
    plan_cache_dir: ''            # `isac mission --plan-cache DIR` (isac_planner.plan_cache); '' off
    plan_cache_key: ''            # set by the mission with the cache: scenario, planner/beamformer params, code
    task_check_budget_s: 1.0      # sensing-task requests: solver seconds of the plan check (answer due in 2 s)
isac_beamformer:
  ros__parameters:
    beam_mode: planned            # planned (the paper) or online (re-solved at the measured position)
    workers: 2                    # processes per multi-slot request
    sca_tolerance: 0.0001         # relative change of the true sum rate
    max_sca_iterations: 60
    max_slot_sca_iterations: 12   # SCA iterations of one slot-path solve (a warm start resumes)
    online_beam_position: slot    # online: beams over the predicted slot path (slot) or the measured point (start)
    user_accel_psd: 0.3           # online: users' constant-velocity Kalman filters, white-acceleration q [m^2/s^3] per axis
    user_initial_speed_std: 10.0  # online: prior std [m/s] of a new user track's velocity components
    max_request_s: 900.0          # a request still running then is stopped (error answer, workers terminated)
    max_concurrent_requests: 2    # service requests solved at once (1..3)
    max_queued_requests: 8        # more wait FIFO behind them; one more is answered "busy" at once
    max_queue_wait_s: 600.0       # a request waiting longer is answered "busy" (the planner retries: 1 s doubling to 8 s)
plant:
  ros__parameters:
    real_time_factor: 2.0         # sim s per wall s (0: as fast as possible, but a loaded machine then drops samples)
    control_rate_hz: 100.0        # controller rate; the command is held in between (zero-order hold)
    physics_rate_hz: 1000.0       # RK4 rate of the vehicle physics (never the planner's 10 ms grid)
    rotor_saturation: true        # every rotor clamped to [0, xi_max^2] (max_thrust_to_weight of the vehicle)
    profile_wait_s: 10.0          # wall s to wait for the control profile matching the waypoints' stamp
    odometry_decimation: 1        # odometry at the control rate (100 Hz)
    lock_step: true               # enter a slot only once its beams are published: reproducible
    lock_step_timeout_s: 120.0
    use_feedforward: true         # 6-DoF control profile as feed-forward (P2)
    follow_revisions: true        # adopt plan revisions (replans) at their slot boundary; false: initial plan only
    wind_force_n: [0.0, 0.0]      # disturbances: off by default
    gust_std_n: 0.0
    gust_tau_s: 2.0
    odom_pos_std_m: 0.0
    odom_vel_std_mps: 0.0
    motor_tau_s: 0.0
    seed: 0
    # cascaded PID of the plant (uav_dynamics_sim.controller.TrackerGains; SI units, angles in rad)
    tracker.kp_pos: 6.75          # outer loop: triple pole at s = -1.5 rad/s (3a^2, 3a, a^3)
    tracker.kd_pos: 4.5
    tracker.ki_pos: 3.375
    tracker.i_pos_limit: 8.0      # integrator cap [m/s^2]: above the gale's 5 m/s^2 wind
    tracker.kp_att: 144.0         # attitude loop 12 rad/s, critically damped (phase margin behind a 50 ms motor lag)
    tracker.kd_att: 24.0
    tracker.ki_att: 0.0
    tracker.i_att_limit: 5.0
    tracker.kp_yaw: 9.0
    tracker.kd_yaw: 6.0
    tracker.max_tilt_rad: 1.3
    tracker.attitude_filter_rad_s: 10.0   # command filter of 3-DoF attitude steps (0: off)
    tracker.thrust_margin: 0.9
sensing_monitor:
  ros__parameters:
    max_pending: 2000
isac_world:                       # the world node (isac_world): ground truth and the users' reports
  ros__parameters:
    world: static                 # world profile (isac_common/config/worlds.yaml); --world sets it
    seed: 0                       # the mission seed (--seed sets it, as plant.seed); streams world.tracks / world.reports
    report_period_s: 0.5          # user reports received every 0.5 s (2 Hz)
    report_latency_s: 0.3         # a report is the truth 0.3 s before its receipt ...
    report_noise_m: 2.0           # ... plus Gaussian noise, std 2 m per axis (covariance noise^2 I)
    report_dropout: 0.0           # probability that one user's report of a tick is lost
    truth_rate_hz: 10.0           # ground truth on isac/world/users [Hz]
    tasks_file: ''                # sensing tasks sent to isac/sensing/add_task at their at_s (--tasks sets it)
    task_service_timeout_s: 10.0  # a request is given up this long after its at_s (or its call) [s of plan time]
visualizer:
  ros__parameters:
    update_period_s: 0.5           # sim s between /isac/markers scenes within a slot (every slot and plan too)
    grid_cell_m: 10.0             # beam-pattern ground grid cell [m]
    grid_margin_m: 60.0           # grid margin around users, targets, start, goal [m]
recorder:
  ros__parameters:
    storage: mcap                 # mcap or sqlite3
isac_mission:
  ros__parameters:
    # the flight verdict of `isac mission` (isac_analysis.verdict): "done" (exit 0) only when every
    # bound holds, else "completed with violations" (exit 3); metrics.json `verdict` says which
    flight_tolerance_m: 1.0             # final position error allowed [m]; >= the planner's terminal_tol_m (0.5 m)
    max_below_threshold_fraction: 0.01  # time with a target below its sensing threshold, of the horizon
    max_saturation_fraction: 0.05       # time with a rotor clamped to its range, of the flight
live:                             # isac mission --live (isac_live live; docs/CONTRACTS.md "isac_live")
  ros__parameters:
    port: 8765                    # WebSocket port; --port sets it (0: a free one, printed)
    host: 127.0.0.1               # address to listen on (0.0.0.0: every interface)
    namespace: ''                 # the graph's namespace ('' = topics at /)
    message_backlog_size: 1024    # foxglove-sdk's queue per client; a client that does not read loses the oldest
    queue_depth: 4096             # queue between the ROS callbacks and the forwarder; full: the oldest dropped
    scene_period_s: 0.1           # sim s between scene / path updates
    status_period_s: 1.0          # wall s between /isac/live/status samples
