"""ROS domain ids for isolated graphs (tests, sweep cells): an id is held by binding TCP
port 32768 + id on localhost, as ament_cmake_ros's domain_coordinator does, so that
concurrent runs on one machine never share a domain."""
from __future__ import annotations

import socket
from typing import Iterable


def reserve_domain(candidates: Iterable[int], taken: Iterable[int] = ()) -> tuple[int, socket.socket]:
    """The first free id among ``candidates`` (skipping ``taken``) and the socket that holds it;
    close the socket to release the id."""
    skip = set(taken)
    for domain in candidates:
        if domain in skip:
            continue
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind(('127.0.0.1', 32768 + domain))
        except OSError:
            s.close()
            continue
        return domain, s
    raise RuntimeError('no free ROS domain id')
