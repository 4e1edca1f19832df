"""The online beamformer's slot path: feed-forward prediction (uav_dynamics_sim.predict) from a
measured state with the plan's control of the slot held, compared with the same flight integrated
independently (scipy's DOP853 at rtol 1e-11 on the model's equations; the prediction is RK4 at
Ts / K)."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from isac_common.scenario import load_scenario
from uav_dynamics_sim.conversions import euler_to_quaternion
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel
from uav_dynamics_sim import vehicle_models
from uav_dynamics_sim.predict import predict_positions, quaternion_to_euler

SCN = load_scenario('paper')
K = 50


@pytest.mark.parametrize('model_cls, x0, controls', [
    (ThreeDofModel, SCN.initial_state_3dof, [[2.0, -1.2], [1.0, 0.4]]),
    (SixDofModel, SCN.initial_state_6dof, [[100.0, -50.0, 10.0], [-80.0, 30.0, 0.0]]),
])
def test_prediction_from_the_state_at_a_slot_start_is_the_planned_slot_path(model_cls, x0, controls) -> None:
    model = model_cls(SCN.vehicle_params())
    Ts = SCN.slot_duration_s

    def fly(x, u):   # DOP853 through one slot with its control held, sampled on the K + 1 grid times
        sol = solve_ivp(lambda _t, y: model.f(y, np.asarray(u, float)), (0.0, Ts), np.asarray(x, float),
                        method='DOP853', t_eval=np.linspace(0.0, Ts, K + 1), rtol=1e-11, atol=1e-10)
        assert sol.success
        return sol.y.T
    # "measure" the state at the start of slot 1 as odometry carries it (euler angles via a quaternion)
    x1 = fly(x0, controls[0])[-1]
    if model.nx == 10:
        e = quaternion_to_euler(*euler_to_quaternion(*x1[4:7]))
        np.testing.assert_allclose(e, x1[4:7], atol=1e-12)
        meas = vehicle_models.spec_of(model).state_from_measurement(x1[:2], x1[2:4], e, x1[7:10])
    else:
        meas = vehicle_models.spec_of(model).state_from_measurement(x1[:2], x1[2:4])
    path = predict_positions(model, meas, np.asarray(controls[1], float), Ts / K, K)
    assert path.shape == (K + 1, 2)
    truth = fly(x1, controls[1])[:, :2]
    err = float(np.abs(path - truth).max())
    assert err < 1e-7, err        # measured 5e-10 (RK4 at Ts / K); a wrong control, state or step is metres off


def test_prediction_rejects_a_diverging_rollout() -> None:
    model = ThreeDofModel(SCN.vehicle_params())
    with pytest.raises(ValueError, match='diverged'):
        predict_positions(model, [np.inf, 0.0, 0.0, 0.0], [0.0, 0.0], 0.01, 3)


@pytest.mark.parametrize('model_id, x0, controls', [
    ('3dof', SCN.initial_state_3dof, [[2.0, -1.2], [1.0, 0.4]]),
    ('6dof', SCN.initial_state_6dof, [[100.0, -50.0, 10.0], [-80.0, 30.0, 0.0]]),
])
def test_online_slot_path_from_the_plants_odometry(model_id, x0, controls) -> None:
    """online_beams.predicted_path from the plant's odometry message of the state at slot 1's start
    (uav_dynamics_sim.conversions.odometry_msg; read back by state_from_odometry) with the
    profile's slot-1 control held: the DOP853 flight of slot 1 (a wrong state entry, slot index or
    control is metres off)."""
    pytest.importorskip('nav_msgs.msg')
    from isac_msgs.msg import ControlProfile
    from isac_beamformer.online_beams import predicted_path
    from uav_dynamics_sim.conversions import odometry_msg, stamp
    model = vehicle_models.get(model_id).make(SCN.vehicle_params())
    Ts = SCN.slot_duration_s

    def fly(x, u):
        sol = solve_ivp(lambda _t, y: model.f(y, np.asarray(u, float)), (0.0, Ts), np.asarray(x, float),
                        method='DOP853', t_eval=np.linspace(0.0, Ts, K + 1), rtol=1e-11, atol=1e-10)
        assert sol.success
        return sol.y.T
    x1 = fly(x0, controls[0])[-1]
    x_odom = np.zeros(10)
    x_odom[:len(x1)] = x1                       # a 3-DoF state: level, no rates (what its model assumes)
    odom = odometry_msg(x_odom, stamp(Ts), SCN.altitude)
    prof = ControlProfile(model=model_id, slot_times=[0.0, Ts, 2 * Ts], num_controls=len(controls[0]),
                          values=[float(v) for u in controls for v in u], initial_state=[float(v) for v in x0],
                          integration_step_s=Ts / K)
    path = predicted_path(prof, SCN, 1, x1[:2].copy(), odom, Ts, 'slot')
    truth = fly(x1, controls[1])[:, :2]
    assert path.shape == (K + 1, 2)
    err = float(np.abs(path - truth).max())
    assert err < 1e-7, err


def test_a_slot_is_predicted_with_the_profile_of_the_revision_in_force_not_the_newest():
    """A replan for a later boundary (or one the plant refuses) arrives while a slot is flown: the
    slot's path is predicted with the profile of the revision whose beams are in force there."""
    from isac_beamformer.online_beams import ProfilesByRevision
    from isac_msgs.msg import ControlProfile
    book = ProfilesByRevision()
    p0, p1, p2 = (ControlProfile(revision=r, first_slot=f) for r, f in ((0, 0), (1, 2), (2, 4)))
    for p in (p0, p1, p2):
        book.offer(p)
    assert book.in_force(0) is p0 and book.in_force(1) is p1 and book.in_force(2) is p2
    assert book.in_force(3) is None                       # a revision without a profile (P0): none
    fresh = ControlProfile(revision=0)                    # a new initial plan replaces them all
    book.offer(fresh)
    assert book.in_force(0) is fresh and book.in_force(1) is None and book.in_force(2) is None
