"""Leases of ROS_DOMAIN_IDs, so concurrent tests and benchmarks on one machine never share one.

A lease is an exclusive ``flock`` on ``<tmp>/abs_ros_domains/<id>.lock`` over ids 1..101 (the
range that is safe for Fast DDS on Linux: its UDP ports stay below the ephemeral range).  The
search starts at ``(pid * 37 + n) % 101 + 1`` for the n-th lease of a process, so consecutive
users also avoid a domain whose last participants are still going away, and a domain whose RTPS
UDP ports are bound by anyone outside the scheme (a stack started by hand) is skipped.
"""

from __future__ import annotations

import fcntl
import itertools
import os
import tempfile
from pathlib import Path

DOMAIN_ID_MIN, DOMAIN_ID_MAX = 1, 101
_DOMAIN_LOCK_DIR = Path(tempfile.gettempdir()) / 'abs_ros_domains'
_lease_counter = itertools.count()


class DomainLeaseError(RuntimeError):
    """Every domain id of the range is leased or in use."""


class DomainLease:
    """Exclusive use of one ROS_DOMAIN_ID on this machine while the lease is held."""

    def __init__(self, domain_id: int, fd: int):
        self.domain_id = domain_id
        self._fd = fd

    @classmethod
    def acquire(cls) -> 'DomainLease':
        _DOMAIN_LOCK_DIR.mkdir(parents=True, exist_ok=True)
        span = DOMAIN_ID_MAX - DOMAIN_ID_MIN + 1
        start = (os.getpid() * 37 + next(_lease_counter)) % span
        for offset in range(span):
            domain_id = DOMAIN_ID_MIN + (start + offset) % span
            fd = os.open(_DOMAIN_LOCK_DIR / f'{domain_id}.lock', os.O_RDWR | os.O_CREAT, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                continue
            if domain_ports_in_use(domain_id):  # someone outside the lease scheme is on it
                os.close(fd)
                continue
            return cls(domain_id, fd)
        raise DomainLeaseError(f'all ROS domain ids {DOMAIN_ID_MIN}..{DOMAIN_ID_MAX} are leased')

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)  # closing drops the flock
            self._fd = -1


def _bound_udp_ports() -> set[int]:
    ports = set()
    for table in ('/proc/net/udp', '/proc/net/udp6'):
        try:
            with open(table) as f:
                next(f)  # header
                for line in f:
                    local = line.split()[1]  # hex address:hex port
                    ports.add(int(local.rsplit(':', 1)[1], 16))
        except (OSError, StopIteration, IndexError, ValueError):
            continue
    return ports


def domain_ports_in_use(domain_id: int) -> list[int]:
    """UDP ports of DDS domain `domain_id` bound on this machine (RTPS port mapping: every
    participant binds 7400 + 250*domain + 10 + 2*k and +11 + 2*k), i.e. a live participant
    of some process that does not use these leases (a stack started by hand, another tool).
    """
    base = 7400 + 250 * domain_id
    return sorted(p for p in _bound_udp_ports() if base <= p < base + 250)
