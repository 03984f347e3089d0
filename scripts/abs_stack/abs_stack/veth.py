"""Two network namespaces joined by a veth pair: two hosts on one machine, for the test and the
benchmark of the graph split across hosts (docs/two_hosts.md).

Each namespace has its loopback and one end of the veth, with an address of its own
(10.203.<n>.1 and .2/24) and a multicast route onto the veth (SUBNET discovery), and no route
anywhere else: nothing can leave the pair.  Both namespaces are deleted on exit (deleting a
namespace deletes its veth end, and with it the pair), whatever happened.  Needs root (or
CAP_NET_ADMIN and CAP_SYS_ADMIN): :func:`unavailable` says why not where it cannot be done.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

IP = shutil.which("ip") or "/usr/sbin/ip"


@dataclass(frozen=True)
class VethLink:
    """The two namespaces and their veth ends (names of 15 characters at most)."""

    vehicle_ns: str
    abs_ns: str
    vehicle_if: str
    abs_if: str
    vehicle_address: str
    abs_address: str

    def exec_argv(self, namespace: str, argv: list[str]) -> list[str]:
        """``argv`` run inside ``namespace`` (``ip netns exec``; the environment is kept)."""
        return [IP, "netns", "exec", namespace, *argv]

    def byte_counters(self) -> int:
        """Bytes sent plus received on the vehicle end of the veth so far."""
        total = 0
        for direction in ("tx_bytes", "rx_bytes"):
            path = f"/sys/class/net/{self.vehicle_if}/statistics/{direction}"
            total += int(_ip("netns", "exec", self.vehicle_ns, "cat", path).strip())
        return total

    def set_down(self) -> None:
        """Take the link down (the vehicle end; the pair then carries nothing)."""
        _ip("-n", self.vehicle_ns, "link", "set", self.vehicle_if, "down")


def _ip(*args: str) -> str:
    result = subprocess.run([IP, *args], capture_output=True, text=True, timeout=30)
    if result.returncode != 0:
        raise OSError(f"ip {' '.join(args)}: {result.stderr.strip() or result.returncode}")
    return result.stdout


def unavailable() -> str | None:
    """Why two namespaces cannot be made here (None: they can)."""
    if not Path(IP).is_file():
        return "the ip command (iproute2) is not installed"
    probe = f"absprobe{os.getpid()}"
    try:
        _ip("netns", "add", probe)
    except OSError as error:
        return f"cannot create a network namespace: {error}"
    try:
        _ip("netns", "del", probe)
    except OSError:
        pass
    return None


@contextmanager
def veth_link(index: int) -> Iterator[VethLink]:
    """The pair for one test or benchmark; ``index`` (0-255, e.g. its ROS domain) keeps
    concurrent users' names and addresses apart.
    """
    tag = f"{os.getpid() % 100000}{index:03d}"[-8:]
    link = VethLink(f"absveh{tag}", f"absecu{tag}", f"av{tag}", f"ae{tag}",
                    f"10.203.{index}.1", f"10.203.{index}.2")
    created = []
    try:
        for namespace in (link.vehicle_ns, link.abs_ns):
            _ip("netns", "add", namespace)
            created.append(namespace)
        _ip("link", "add", link.vehicle_if, "type", "veth", "peer", "name", link.abs_if)
        for namespace, interface, address in ((link.vehicle_ns, link.vehicle_if,
                                               link.vehicle_address),
                                              (link.abs_ns, link.abs_if, link.abs_address)):
            _ip("link", "set", interface, "netns", namespace)
            _ip("-n", namespace, "addr", "add", f"{address}/24", "dev", interface)
            _ip("-n", namespace, "link", "set", "lo", "up")
            _ip("-n", namespace, "link", "set", interface, "up", "multicast", "on")
            _ip("-n", namespace, "route", "add", "224.0.0.0/4", "dev", interface)
        yield link
    finally:
        for namespace in created:
            try:
                _ip("netns", "del", namespace)
            except OSError:
                pass
        try:  # only left if the pair was made but never moved into a namespace
            _ip("link", "del", link.vehicle_if)
        except OSError:
            pass
