"""3-DoF and 6-DoF quadrotor models (paper eqs. 13, 21/36), cascaded PID tracker and the simulated plant node."""
