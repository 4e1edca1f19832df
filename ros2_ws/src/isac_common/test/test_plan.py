"""The plain plan record and its one conversion each way (isac_common.plan): the message fields of a
hand-written plan, field by field, and the record read back from them."""
import numpy as np
import pytest

from isac_common.plan import Plan, plan_from_messages, plan_to_messages

pytest.importorskip('isac_msgs.msg', reason='isac_msgs not built (run make setup)')


def _plan(**kw):
    base = dict(scheme='P1', t=np.array([4.0, 5.0, 6.0]), position=np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]),
                velocity=np.array([[2.0, 2.0]] * 3), acceleration=np.zeros((3, 2)),
                attitude=np.array([[0.0, 0.0, 0.5]] * 3), model='3dof', slot_times=np.array([4.0, 5.0, 6.0]),
                controls=np.array([[0.1, 0.2], [0.3, 0.4]]), initial_state=np.array([1.0, 2.0, 2.0, 2.0]),
                integration_step_s=0.01, revision=2, first_slot=2)
    base.update(kw)
    return Plan(**base)


def test_plan_to_messages_writes_every_field_and_reads_back():
    from builtin_interfaces.msg import Time
    st = Time(sec=5, nanosec=250)
    wp, prof = plan_to_messages(_plan(), 100.0, st)
    assert [(p.x, p.y, p.z) for p in wp.position] == [(1.0, 2.0, 100.0), (3.0, 4.0, 100.0), (5.0, 6.0, 100.0)]
    assert list(wp.t) == [4.0, 5.0, 6.0] and [(v.x, v.y, v.z) for v in wp.attitude] == [(0.0, 0.0, 0.5)] * 3
    assert (prof.model, prof.num_controls, list(prof.values)) == ('3dof', 2, [0.1, 0.2, 0.3, 0.4])
    assert list(prof.slot_times) == [4.0, 5.0, 6.0] and prof.integration_step_s == 0.01
    for m in (wp, prof):
        assert (m.revision, m.first_slot, m.header.stamp, m.header.frame_id) == (2, 2, st, 'map')
    back = plan_from_messages(wp, prof)
    assert (back.scheme, back.model, back.revision, back.first_slot, back.stamp, back.has_profile) == \
        ('P1', '3dof', 2, 2, st, True)
    for name in ('t', 'position', 'velocity', 'acceleration', 'attitude', 'slot_times', 'controls', 'initial_state'):
        np.testing.assert_array_equal(getattr(back, name), getattr(_plan(), name), err_msg=name)


def test_a_model_free_plan_has_no_controls_and_waypoints_alone_no_profile():
    from builtin_interfaces.msg import Time
    wp, prof = plan_to_messages(_plan(model='none', controls=np.zeros((2, 0))), 100.0, Time())
    assert (prof.num_controls, list(prof.values)) == (0, [])
    assert plan_from_messages(wp, prof).controls.shape == (2, 0)
    alone = plan_from_messages(wp)
    assert (alone.model, alone.has_profile, len(alone.initial_state), alone.integration_step_s) == ('none', False, 0, 0.0)
    wp.velocity, wp.acceleration, wp.attitude = [], [], []
    empty = plan_from_messages(wp)
    assert empty.velocity is None and empty.acceleration is None and empty.attitude is None
