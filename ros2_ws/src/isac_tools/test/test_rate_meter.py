"""`isac topic hz` arithmetic (ros2cli.topic.RateMeter) on synthetic arrival times: deterministic,
where the graph test can only bound a rate measured on a loaded machine."""
import pytest

from isac_tools.ros2cli.topic import RateMeter, format_rate


def test_steady_100_hz_and_window() -> None:
    m = RateMeter(window=200)
    assert m.stats() is None
    for k in range(501):
        m.tick(1_000_000_000 + k * 10_000_000)        # every 10 ms
    rate, lo, hi, std, n = m.stats()
    assert rate == pytest.approx(100.0, rel=1e-12) and lo == hi == pytest.approx(0.01)
    assert std == pytest.approx(0.0, abs=1e-15) and n == 200
    assert format_rate(m.stats()).startswith('average rate: 100.000\n\tmin: 0.010s max: 0.010s')


def test_bursts_average_to_the_mean_interval() -> None:
    m = RateMeter(window=4)
    for t_ms in (0, 10, 10, 40, 50):                  # deltas 10, 0, 30, 10 ms
        m.tick(t_ms * 1_000_000)
    rate, lo, hi, std, n = m.stats()
    assert n == 4 and rate == pytest.approx(1000.0 / 12.5) and (lo, hi) == pytest.approx((0.0, 0.03))
    assert std == pytest.approx(((2.5 ** 2 + 12.5 ** 2 + 17.5 ** 2 + 2.5 ** 2) / 4) ** 0.5 * 1e-3)


def test_time_going_backwards_restarts_the_window() -> None:
    m = RateMeter(window=10)
    for t in (5_000, 6_000, 7_000):
        m.tick(t)
    m.tick(1_000)                                      # sim time reset
    assert m.stats() is None
    m.tick(3_000)
    assert m.stats()[0] == pytest.approx(1e9 / 2_000) and m.stats()[4] == 1
