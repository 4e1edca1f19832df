"""ROS domain ids for isolated graphs (tests, sweep cells): an id is held by binding TCP port
``PORT_BASE + id`` on localhost (the idea of ament_cmake_ros's domain_coordinator), so that
concurrent runs on one machine never share a domain.

Why ``PORT_BASE`` = 30000: the ports 30000..30232 lie below the Linux ephemeral range (the kernel
default ``net.ipv4.ip_local_port_range`` is 32768-60999; 32768 + id, domain_coordinator's choice,
is inside it).  A port inside that range can be held at any moment by some process's outgoing
connection, so a free domain would look taken, and our listening-less bind would in turn take a
port from the kernel's pool.  Below the range a port is only ever held by an explicit bind.
"""
from __future__ import annotations

import socket
from typing import Iterable

PORT_BASE = 30000
MAX_DOMAIN_ID = 232          # the largest ROS domain id Fast DDS maps to valid UDP ports


def reservation_port(domain: int) -> int:
    """The localhost TCP port that holds ``domain``."""
    if not 0 <= int(domain) <= MAX_DOMAIN_ID:
        raise ValueError(f'ROS domain id must be in 0..{MAX_DOMAIN_ID}, got {domain}')
    return PORT_BASE + int(domain)


def reserve_domain(candidates: Iterable[int], taken: Iterable[int] = ()) -> tuple[int, socket.socket]:
    """The first free id among ``candidates`` (skipping ``taken``) and the socket that holds it;
    close the socket to release the id.  RuntimeError when every candidate is held."""
    skip = set(taken)
    for domain in candidates:
        if domain in skip:
            continue
        port = reservation_port(domain)
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            s.bind(('127.0.0.1', port))
        except OSError:
            s.close()
            continue
        return int(domain), s
    raise RuntimeError('no free ROS domain id')
