"""A deadline that ends the process with a chosen exit code and needs no GIL.

Why: rclpy's ``destroy_node`` can fail to return while holding the GIL (``spin.run_node``'s
teardown), so no Python thread or signal handler can run to end the process, and
``faulthandler``'s watchdog, which runs in C, can only exit with code 1 -- the code of a failed
run, although the run ended well before its teardown.

How: a POSIX timer (``timer_create``) with ``SIGEV_THREAD`` notification.  When it expires,
glibc calls the notification function in a thread of its own with the timer's ``sigval``; the
function is libc's ``_exit`` and the ``sigval`` the exit code, so no Python code runs at all.
Linux and glibc only (``timer_create`` is in libc since glibc 2.34, in librt before).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import math
import os

CLOCK_MONOTONIC = 1
SIGEV_THREAD = 2


class _Sigevent(ctypes.Structure):
    """glibc's ``struct sigevent`` (64 bytes) with its ``_sigev_thread`` member."""

    _fields_ = [
        ("sigev_value", ctypes.c_void_p),  # union sigval: the exit code, in its low 32 bits
        ("sigev_signo", ctypes.c_int),
        ("sigev_notify", ctypes.c_int),
        ("sigev_notify_function", ctypes.c_void_p),
        ("sigev_notify_attributes", ctypes.c_void_p),
        ("_padding", ctypes.c_int * 8),
    ]


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


@functools.cache
def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(None, use_errno=True)


@functools.cache
def _timer_library() -> ctypes.CDLL:
    """The library that has ``timer_create``: libc (glibc >= 2.34) or librt; OSError if none
    has (not Linux/glibc).
    """
    libc = _libc()
    if hasattr(libc, "timer_create"):
        return libc
    librt = ctypes.util.find_library("rt")
    if librt is None:
        raise OSError("no timer_create: neither libc nor librt has it")
    return ctypes.CDLL(librt, use_errno=True)


class ExitTimer:
    """``_exit(exit_code)`` of this process ``delay_s`` seconds (monotonic) after it is armed,
    unless cancelled first.

    Args:
        delay_s: seconds from arming to the exit, > 0.
        exit_code: the process exit code, 0-255.
    """

    def __init__(self, delay_s: float, exit_code: int):
        if not (delay_s > 0.0 and math.isfinite(delay_s)):
            raise ValueError(f"delay_s must be a finite number > 0, got {delay_s!r}")
        if not 0 <= exit_code <= 255:
            raise ValueError(f"exit_code must be 0-255, got {exit_code!r}")
        self.delay_s = delay_s
        self.exit_code = exit_code
        self._timer: ctypes.c_void_p | None = None

    def arm(self) -> None:
        """Create and start the timer; OSError if the system cannot."""
        library = _timer_library()
        event = _Sigevent(sigev_value=self.exit_code or None, sigev_notify=SIGEV_THREAD,
                          sigev_notify_function=ctypes.cast(_libc()._exit, ctypes.c_void_p).value)
        timer = ctypes.c_void_p()
        if library.timer_create(CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)):
            error = ctypes.get_errno()
            raise OSError(error, f"timer_create: {os.strerror(error)}")
        seconds = int(self.delay_s)
        expiry = _Itimerspec(it_value=_Timespec(seconds, int((self.delay_s - seconds) * 1e9)))
        if library.timer_settime(timer, 0, ctypes.byref(expiry), None):
            error = ctypes.get_errno()
            library.timer_delete(timer)
            raise OSError(error, f"timer_settime: {os.strerror(error)}")
        self._timer = timer

    def cancel(self) -> None:
        """Delete the timer (nothing if it is not armed)."""
        if self._timer is not None:
            _timer_library().timer_delete(self._timer)
            self._timer = None
