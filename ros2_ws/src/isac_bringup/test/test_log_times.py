"""The recorder's log times (isac_bringup.recorder.LogTimes, no ROS graph): the reception time, raised
where needed so that log times never decrease along a topic; topics apart; sim time when asked."""
from isac_bringup.recorder import LogTimes


def test_log_times_never_decrease_along_a_topic():
    lt = LogTimes()
    got = [lt.stamp('/a', {'received_timestamp': ns}) for ns in (500, 300, 300, 1000, 999)]
    assert got == [500, 501, 502, 1000, 1001]
    assert lt.stamp('/b', {'received_timestamp': 200}) == 200       # another topic: its own order
    assert lt.stamp('/a', None) > 1001                                # no reception time: the system clock


def test_log_times_from_the_sim_clock():
    now = iter([7, 7, 5])
    lt = LogTimes(lambda: next(now))
    assert [lt.stamp('/c', {'received_timestamp': 10**18}) for _ in range(3)] == [7, 8, 9]
