# Paper scenario: Section IV and Table II of "A Control-based Design of Beamforming and
# Trajectory for UAV-Enabled ISAC System". Values the paper leaves open follow docs/ARCHITECTURE.md ("Defaults for what the paper leaves open")
# (horizon 30 s, 60 slots, 6 x 3 target grid).
name: paper
altitude: 100.0            # z_u [m]
num_antennas: 12           # N, vertical ULA, half-wavelength spacing
p_max_w: 0.5               # P_max [W]
beta0_db: -60.0            # channel power at 1 m [dB]
noise_power_dbm: -110.0    # sigma_m^2 [dBm]
path_loss_exponent: 2.0    # alpha
v_max: 30.0                # V_max [m/s]
users:                     # p_1 ... p_8 [m]
  - [370.0, 400.0]
  - [380.0, 345.0]
  - [420.0, 300.0]
  - [470.0, 275.0]
  - [530.0, 275.0]
  - [580.0, 300.0]
  - [620.0, 345.0]
  - [630.0, 400.0]
user_weights: [1, 1, 1, 1, 1, 1, 1, 1]   # rho_m
# J = 18 sensing points: 6 x 3 grid on the 80 m x 20 m rectangle centred at (500, 600).
targets:
  - [460.0, 590.0]
  - [476.0, 590.0]
  - [492.0, 590.0]
  - [508.0, 590.0]
  - [524.0, 590.0]
  - [540.0, 590.0]
  - [460.0, 600.0]
  - [476.0, 600.0]
  - [492.0, 600.0]
  - [508.0, 600.0]
  - [524.0, 600.0]
  - [540.0, 600.0]
  - [460.0, 610.0]
  - [476.0, 610.0]
  - [492.0, 610.0]
  - [508.0, 610.0]
  - [524.0, 610.0]
  - [540.0, 610.0]
gain_threshold_dbm: -40.0  # Theta_j^th = 1e-7 W for every target (scalar or per-target list)
start: [450.0, 525.0]      # p_I
goal: [550.0, 525.0]       # p_F
horizon_s: 30.0
num_slots: 60
initial_state_3dof: [450.0, 525.0, -12.0, -27.4955]
initial_state_6dof: [450.0, 525.0, -1.0, -15.0, 0.67638, -0.001, -0.26295, 0.0, 0.0, 0.0]
vehicle:                   # Table II; passed to uav_dynamics_sim.vehicle.VehicleParams.from_dict
  mass: 3.0
  g: 9.8
  arm_length: 0.3
  k_p: 4.848e-5
  k_m: 8.891e-7
  k_d: 0.11
  k_dx: 0.11
  k_dy: 0.11
  k_dz: 0.2
  k_dmx: 1.6e-2
  k_dmy: 1.6e-2
  k_dmz: 0.1
  i_m: 8.02e-4
  i_xx: 4.29e-2
  i_yy: 4.29e-2
  i_zz: 7.703e-2
