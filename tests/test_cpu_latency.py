"""abs_stack.cpu_latency: the PM QoS request run_stack.sh holds while the nodes run."""

from __future__ import annotations

import os
import struct
from pathlib import Path

import pytest

from abs_stack.cpu_latency import (MAX_REQUEST_US, cpuidle_driver, cpu_wakeup_latency, describe,
                                   parse_request)

pytestmark = pytest.mark.unit


def open_descriptors(path: Path) -> int:
    """How many of this process's file descriptors point at ``path``."""
    fds = Path("/proc/self/fd")
    return sum(1 for fd in fds.iterdir() if os.path.realpath(fd) == str(path.resolve()))


def test_request_is_written_as_s32_and_withdrawn_on_exit(tmp_path):
    device = tmp_path / "cpu_dma_latency"  # a plain file stands in for the device
    device.write_bytes(b"")
    driver = tmp_path / "current_driver"  # a machine whose idle states the request governs
    driver.write_text("haltpoll\n")
    with cpu_wakeup_latency(5, device, driver) as request:
        assert request.held and request.requested_us == 5 and request.reason == ""
        assert struct.unpack("=i", device.read_bytes()) == (5,)
        assert open_descriptors(device) == 1  # the request lasts as long as this descriptor
    assert open_descriptors(device) == 0
    assert describe(request) == "CPU wake-up latency held at 5 us"


def test_request_is_withdrawn_when_the_body_raises(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    with pytest.raises(RuntimeError):
        with cpu_wakeup_latency(0, device):
            raise RuntimeError("a failed run")
    assert open_descriptors(device) == 0


def test_a_device_that_cannot_be_opened_lets_the_run_go_on_and_says_why(tmp_path):
    with cpu_wakeup_latency(0, tmp_path / "missing") as request:
        assert not request.held and request.requested_us == 0
        assert "No such file" in request.reason
    assert describe(request).startswith("CPU wake-up latency of 0 us not held (")


def test_off_asks_for_nothing(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    driver = tmp_path / "current_driver"
    driver.write_text("haltpoll\n")
    with cpu_wakeup_latency(None, device, driver) as request:
        assert request.as_dict() == {"requested_us": None, "held": False, "reason": "",
                                     "idle_driver": "haltpoll"}
        assert device.read_bytes() == b"" and open_descriptors(device) == 0
    assert describe(request) == "no CPU wake-up latency request"


@pytest.mark.parametrize("text, expected", [("0", 0), ("20", 20), ("off", None), (" OFF ", None),
                                            (str(MAX_REQUEST_US), MAX_REQUEST_US)])
def test_parse_request(text, expected):
    assert parse_request(text) == expected


@pytest.mark.parametrize("text, match", [("-1", "outside"), (str(MAX_REQUEST_US + 1), "outside"),
                                         ("1.5", "whole number"), ("fast", "whole number")])
def test_parse_request_refuses_bad_values(text, match):
    with pytest.raises(ValueError, match=match):
        parse_request(text)


def test_a_request_on_a_machine_without_a_cpuidle_driver_says_it_changes_nothing(tmp_path):
    device = tmp_path / "cpu_dma_latency"
    device.write_bytes(b"")
    driver = tmp_path / "current_driver"
    driver.write_text("none\n")  # what the kernel shows without one: idle is a plain halt
    with cpu_wakeup_latency(0, device, driver) as request:
        assert request.held and request.idle_driver == "none"
    assert describe(request) == ("CPU wake-up latency held at 0 us, to no effect (no cpuidle "
                                 "driver: idle CPUs halt whatever is requested)")


def test_the_cpuidle_driver_is_named_or_unknown(tmp_path):
    driver = tmp_path / "current_driver"
    driver.write_text("intel_idle\n")
    assert cpuidle_driver(driver) == "intel_idle"
    assert cpuidle_driver(tmp_path / "missing") is None
    driver.write_text("")
    assert cpuidle_driver(driver) is None
