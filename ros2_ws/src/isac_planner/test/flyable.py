"""Independent flyability check of a published plan (shared by test_plan.py and test_acceptance.py).

The published controls are re-integrated with scipy's DOP853 at tight tolerance (not the planner's
fixed-step RK4) and sampled every 1 ms; the rotor speeds squared are recomputed from (34) and the
lift (20) written out here, the gains (12) with ``isac_beamformer.channel`` and the planned beams
held over each slot.
"""
import numpy as np
from scipy.integrate import solve_ivp

from isac_beamformer import channel
from uav_dynamics_sim.models import SixDofModel

from isac_planner.trajectory import stack_beams

FINE_DT = 1e-3


def _fine_states(scn, res, model):
    """DOP853 (rtol 1e-10) through each slot with the slot's control, sampled every FINE_DT."""
    Ts = scn.slot_duration_s
    n_per = int(round(Ts / FINE_DT))
    x = np.asarray(res.initial_state, float)
    xs, slots = [], []
    for n, u in enumerate(np.asarray(res.controls)):
        t_eval = np.arange(n_per + 1) * FINE_DT
        sol = solve_ivp(lambda t, y: model.f(y, u), (0.0, Ts), x, method='DOP853', t_eval=t_eval,
                        rtol=1e-10, atol=1e-9)
        assert sol.success, sol.message
        xs.append(sol.y.T)             # both slot ends, with this slot's control
        slots.append(np.full(n_per + 1, n))
        x = sol.y[:, -1]
    return np.concatenate(xs), np.concatenate(slots), n_per


def _rotor_sq(vp, x, u):
    """xi_i^2 from u1 = s2 - s4, u2 = s3 - s1, u3 = s1 + s3 - s2 - s4, sum s_i = m g / (K_p cos roll cos pitch)."""
    S = vp.mass * vp.g / (vp.k_p * np.cos(x[:, 4]) * np.cos(x[:, 5]))
    u1, u2, u3 = u[:, 0], u[:, 1], u[:, 2]
    return np.column_stack([(S + u3 - 2 * u2) / 4, (S - u3 + 2 * u1) / 4, (S + u3 + 2 * u2) / 4, (S - u3 - 2 * u1) / 4])


def fine_gain_ratios(scn, res, xf, slot) -> np.ndarray:
    """Theta_r,j / Theta_j^th (12) at every fine point (rows, in the order of ``xf``), each slot's
    planned beams held over the whole slot (both ends)."""
    W, G = stack_beams(res.beams)
    out = np.empty((len(xf), scn.num_targets))
    for n in range(scn.num_slots):
        at = slot == n
        k = int(np.sum(at))
        out[at] = channel.beam_pattern_gains(xf[at, :2], np.broadcast_to(W[n], (k,) + W[n].shape),
                                             np.broadcast_to(G[n], (k,) + G[n].shape), scn) / scn.gain_thresholds_w
    return out


def assert_gains_held(scn, res, xf, slot) -> float:
    """(12) >= Theta_j^th at every fine point with the planned beams; returns the worst ratio."""
    r = fine_gain_ratios(scn, res, xf, slot)
    k = int(np.argmin(r.min(axis=1)))
    assert np.all(r >= 1.0), (int(slot[k]), float(r.min()))
    return float(r.min())


def assert_flyable(scn, res, path_tol_m: float = 0.05):
    """Every check of the module docstring; the fine path passes within ``path_tol_m`` of every
    published grid point and waypoint (the acceptance's 0.05 m by default)."""
    assert res.success, res.message
    vp = scn.vehicle_params()
    model = SixDofModel(vp)
    xf, slot, n_per = _fine_states(scn, res, model)
    u = np.asarray(res.controls)[slot]
    s = _rotor_sq(vp, xf, u)
    hover = vp.mass * vp.g / (4 * vp.k_p)
    assert s.min() >= 0.0, s.min() / hover
    assert s.max() <= 2.0 * hover, s.max() / hover
    tilt = np.degrees(np.arccos(np.cos(xf[:, 4]) * np.cos(xf[:, 5])))
    assert tilt.max() < 75.0
    assert np.linalg.norm(xf[:, 2:4], axis=1).max() <= scn.v_max * (1 + 1e-4)
    assert np.linalg.norm(xf[-1, :2] - scn.goal) <= 0.5
    assert_gains_held(scn, res, xf, slot)
    # within path_tol_m of the published trajectory at every published grid point and waypoint
    K = res.info['steps_per_slot']
    step = n_per // K
    pub = res.trajectory.position
    for n in range(scn.num_slots):
        fine = xf[slot == n, :2][::step]                 # the slot's K+1 grid times
        assert np.max(np.linalg.norm(fine - pub[n * K:(n + 1) * K + 1], axis=1)) <= path_tol_m, n
        assert np.linalg.norm(fine[-1] - np.asarray(res.waypoints)[n + 1]) <= path_tol_m, n
    return dict(max_rotor=s.max() / hover, min_rotor=s.min() / hover, tilt=tilt.max())
