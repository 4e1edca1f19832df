"""Domain reservation (isac_bringup.domains): an id is held while its socket is open, a held id is
skipped, the ports lie outside the kernel's ephemeral range, bad ids are refused."""
from pathlib import Path

import pytest

from isac_bringup import domains


def test_reservation_holds_until_closed() -> None:
    # ids near the top of the range (a test session holds one of 1..101)
    first, s1 = domains.reserve_domain(range(200, 233))
    try:
        assert s1.getsockname() == ('127.0.0.1', domains.PORT_BASE + first)
        with pytest.raises(RuntimeError, match='no free ROS domain id'):
            domains.reserve_domain([first])             # held
        second, s2 = domains.reserve_domain(range(200, 233))
        s2.close()
        assert second != first
    finally:
        s1.close()
    back, s3 = domains.reserve_domain([first])           # released by close
    s3.close()
    assert back == first


def test_taken_ids_are_skipped() -> None:
    got, s = domains.reserve_domain(range(210, 233), taken=range(210, 220))
    s.close()
    assert got >= 220


def test_ports_lie_below_the_ephemeral_range() -> None:
    top = domains.reservation_port(domains.MAX_DOMAIN_ID)
    assert domains.reservation_port(0) == domains.PORT_BASE and top < 32768
    rng = Path('/proc/sys/net/ipv4/ip_local_port_range')
    if rng.exists():                                    # this machine's actual range (Linux)
        low, _high = map(int, rng.read_text().split())
        assert top < low


@pytest.mark.parametrize('bad', [-1, 233])
def test_bad_ids_are_refused(bad) -> None:
    with pytest.raises(ValueError, match=r'ROS domain id must be in 0\.\.232'):
        domains.reserve_domain([bad])
