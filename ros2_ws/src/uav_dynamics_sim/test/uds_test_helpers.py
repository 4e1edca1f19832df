"""Shared helpers of the uav_dynamics_sim tests (unique module name: pytest runs with importlib mode)."""
import numpy as np

# Paper Section IV, P2 initial state (33).
P2_X0 = np.array([450.0, 525.0, -1.0, -15.0, 0.67638, -0.001, -0.26295, 0.0, 0.0, 0.0])


def random_6dof_states(rng, n):
    """Random but physically sensible states/controls (all rotor speeds real under U_max)."""
    x = np.column_stack([
        rng.uniform(-500, 500, n), rng.uniform(-500, 500, n),
        rng.uniform(-30, 30, n), rng.uniform(-30, 30, n),
        rng.uniform(-0.9, 0.9, n), rng.uniform(-0.9, 0.9, n), rng.uniform(-np.pi, np.pi, n),
        rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), rng.uniform(-2, 2, n)])
    u = rng.uniform(-1, 1, (n, 3)) * np.array([1e5, 1e5, 2e5])
    return x, u


def smooth_controls(rng, n_slots, amp=(1500.0, 1500.0, 1.5e4)):
    """Doublet patterns (+a, -a, -a, +a) per 4 slots: bounded attitude excursions, open loop."""
    assert n_slots % 4 == 0
    a = rng.uniform(-1, 1, (n_slots // 4, 3)) * np.asarray(amp)
    return np.stack([a, -a, -a, a], axis=1).reshape(-1, 3)
