"""The online beamformer's slot path: feed-forward prediction (uav_dynamics_sim.predict) from a
measured state with the plan's control of the slot held, compared with the planner's rollout of
the same plan (a different code path: uav_dynamics_sim.integrate.rollout, compiled kernels)."""
import numpy as np
import pytest

from isac_common.scenario import load_scenario
from uav_dynamics_sim.conversions import euler_to_quaternion
from uav_dynamics_sim.integrate import rollout
from uav_dynamics_sim.models import SixDofModel, ThreeDofModel
from uav_dynamics_sim.predict import predict_positions, quaternion_to_euler, state_from_measurement

SCN = load_scenario('paper')
K = 50


@pytest.mark.parametrize('model_cls, x0, controls', [
    (ThreeDofModel, SCN.initial_state_3dof, [[2.0, -1.2], [1.0, 0.4]]),
    (SixDofModel, SCN.initial_state_6dof, [[100.0, -50.0, 10.0], [-80.0, 30.0, 0.0]]),
])
def test_prediction_from_the_state_at_a_slot_start_is_the_planned_slot_path(model_cls, x0, controls) -> None:
    model = model_cls(SCN.vehicle_params())
    ro = rollout(model, np.asarray(x0, float), np.asarray(controls, float), SCN.slot_duration_s, K)
    # "measure" the state at the start of slot 1 as odometry carries it (euler angles via a quaternion)
    x1 = ro.x[K]
    if model.nx == 10:
        e = quaternion_to_euler(*euler_to_quaternion(*x1[4:7]))
        np.testing.assert_allclose(e, x1[4:7], atol=1e-12)
        meas = state_from_measurement(10, x1[:2], x1[2:4], e, x1[7:10])
    else:
        meas = state_from_measurement(4, x1[:2], x1[2:4])
    path = predict_positions(model, meas, np.asarray(controls[1], float), SCN.slot_duration_s / K, K)
    assert path.shape == (K + 1, 2)
    np.testing.assert_allclose(path, ro.x[K:2 * K + 1, :2], rtol=0, atol=1e-8)


def test_prediction_rejects_a_diverging_rollout() -> None:
    model = ThreeDofModel(SCN.vehicle_params())
    with pytest.raises(ValueError, match='diverged'):
        predict_positions(model, [np.inf, 0.0, 0.0, 0.0], [0.0, 0.0], 0.01, 3)
