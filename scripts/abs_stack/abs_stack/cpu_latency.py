"""Keep idle CPUs quick to wake while the graph runs: a Linux PM QoS request on
``/dev/cpu_dma_latency``.

Why: one lockstep step wakes a sleeping process at each of its four hops (plant -> estimator ->
mapping -> controller -> plant), and inside each process the DDS receive thread wakes the
executor thread.  When the CPU the woken thread goes to is idle, an idle state's exit latency is
paid on the critical path.  On a virtual machine whose cpuidle driver halts an idle vCPU at once
(``haltpoll`` with ``guest_halt_poll_ns`` = 0), waking it costs an inter-processor interrupt and
an exit to the hypervisor (``bench_graph_speed.py`` measures with and without the request).

How: while the file is open with a 32-bit value written to it, the kernel keeps every CPU out
of idle states whose exit latency exceeds that many microseconds (0: idle CPUs poll).  Closing
the file -- also when the process dies, however it dies -- withdraws the request, so nothing
outlives the run; the descriptor is not inherited by the nodes (O_CLOEXEC, Python's default).
The price: idle CPUs spin for as long as the run lasts.  Opening the device needs root (it is
0600); without it the run goes on at the machine's default and says so in summary.json.

The request acts through the kernel's cpuidle driver, which picks the idle state.  A machine
without one (``/sys/devices/system/cpu/cpuidle/current_driver`` reads ``none``) runs the
architecture's default idle, a plain halt, whatever is requested: the request is held and
changes nothing, which the record says (``idle_driver``) and ``describe`` spells out.
"""

from __future__ import annotations

import argparse
import os
import struct
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

PM_QOS_DEVICE = Path("/dev/cpu_dma_latency")
#: The kernel's cpuidle driver; "none" when it has none (the request then has no effect).
CPUIDLE_DRIVER_FILE = Path("/sys/devices/system/cpu/cpuidle/current_driver")
#: Default request of run_stack.sh and the ring: idle CPUs poll instead of halting.
DEFAULT_MAX_LATENCY_US = 0
#: Largest request the kernel accepts (PM_QOS_DEFAULT_VALUE is 2e9 us: no constraint).
MAX_REQUEST_US = 2_000_000_000


@dataclass(frozen=True)
class LatencyRequest:
    """What was asked and whether the kernel holds it.

    Attributes:
        requested_us: the maximum wake-up latency asked for, microseconds (None: not asked).
        held: True while the request is in force.
        reason: why it is not held ("" when it is, or when nothing was asked).
        idle_driver: the cpuidle driver the request acts through ("haltpoll", "intel_idle",
            ...; "none": there is none and the request changes nothing; None: unknown).
    """

    requested_us: int | None
    held: bool
    reason: str = ""
    idle_driver: str | None = None

    def as_dict(self) -> dict:
        return {"requested_us": self.requested_us, "held": self.held, "reason": self.reason,
                "idle_driver": self.idle_driver}


def cpuidle_driver(path: Path = CPUIDLE_DRIVER_FILE) -> str | None:
    """The kernel's cpuidle driver name, "none" when it has none, None when it cannot be read."""
    try:
        return path.read_text().strip() or None
    except OSError:
        return None


def parse_request(text: str) -> int | None:
    """``--cpu-wakeup-latency-us`` value: an integer number of microseconds in
    [0, MAX_REQUEST_US], or ``off`` (None: no request).  Raises ValueError otherwise.
    """
    if text.strip().lower() == "off":
        return None
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"'{text}' is neither a whole number of microseconds nor 'off'") from None
    if not 0 <= value <= MAX_REQUEST_US:
        raise ValueError(f"{value} us is outside [0, {MAX_REQUEST_US}]")
    return value


def describe(request: LatencyRequest) -> str:
    """One phrase for logs: 'CPU wake-up latency held at 0 us', '... not held (reason)', or
    'no CPU wake-up latency request'.
    """
    if request.requested_us is None:
        return "no CPU wake-up latency request"
    if request.held:
        if request.idle_driver == "none":
            return (f"CPU wake-up latency held at {request.requested_us} us, to no effect (no "
                    "cpuidle driver: idle CPUs halt whatever is requested)")
        return f"CPU wake-up latency held at {request.requested_us} us"
    return f"CPU wake-up latency of {request.requested_us} us not held ({request.reason})"


def request_argument(text: str) -> int | None:
    """argparse ``type`` of ``--cpu-wakeup-latency-us`` (parse_request, argparse's error)."""
    try:
        return parse_request(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


@contextmanager
def cpu_wakeup_latency(max_latency_us: int | None, device: Path = PM_QOS_DEVICE,
                       idle_driver_file: Path = CPUIDLE_DRIVER_FILE) -> Iterator[LatencyRequest]:
    """Hold a PM QoS request of at most ``max_latency_us`` wake-up latency for the body.

    Yields a :class:`LatencyRequest` that names the cpuidle driver; ``held`` is False (with the
    reason) when the device is missing or not writable, and the body runs anyway.  ``None``
    asks for nothing.
    """
    driver = cpuidle_driver(idle_driver_file)
    if max_latency_us is None:
        yield LatencyRequest(None, False, idle_driver=driver)
        return
    try:
        fd = os.open(device, os.O_WRONLY)
    except OSError as error:
        yield LatencyRequest(max_latency_us, False, f"{device}: {error.strerror}", driver)
        return
    try:
        try:
            # The kernel reads a native-endian s32 (or an ASCII hex string).
            os.write(fd, struct.pack("=i", max_latency_us))
        except OSError as error:
            request = LatencyRequest(max_latency_us, False, f"{device}: {error.strerror}",
                                     driver)
        else:
            request = LatencyRequest(max_latency_us, True, idle_driver=driver)
        yield request
    finally:
        os.close(fd)
