"""abs_graph.signal_stop: the first SIGINT/SIGTERM stops, neither a burst nor a wait in progress
can deadlock it."""

import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import pytest

from abs_graph.signal_stop import SignalStop, StopFlag


class BurstingEvent(StopFlag):
    """The stop flag, but in the middle of set() the process signals itself again, as a dying
    multi-threaded parent's pdeathsig burst does."""

    def __init__(self):
        super().__init__()
        self.calls = 0
        self.depth = 0
        self.deepest = 0

    def set(self):
        self.calls += 1
        self.depth += 1
        self.deepest = max(self.deepest, self.depth)
        if self.calls < 5:  # bounded, so a handler that re-enters fails instead of recursing on
            os.kill(os.getpid(), signal.SIGTERM)
            for _ in range(1000):  # the pending Python handler runs at one of these bytecodes
                pass
        super().set()
        self.depth -= 1


@pytest.mark.unit
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_the_first_signal_sets_the_event_and_is_recorded(signum):
    with SignalStop() as stop:
        assert not stop.event.is_set() and stop.signum is None
        os.kill(os.getpid(), signum)
        for _ in range(1000):
            pass
        assert stop.event.is_set()
        assert stop.signum == signum


@pytest.mark.unit
def test_a_later_signal_changes_nothing():
    with SignalStop() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):
            pass
        assert stop.signum == signal.SIGTERM


@pytest.mark.unit
def test_a_signal_inside_the_first_handler_does_not_reenter_it():
    with SignalStop() as stop:
        stop.event.close()
        stop.event = BurstingEvent()
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):
            pass
        assert (stop.event.calls, stop.event.deepest) == (1, 1)
        assert stop.event.is_set()


#: A supervisor's loop at its worst: the main thread is always inside a wait, so the signal's
#: handler runs there.  With a threading.Event it blocked on the Event's lock (20 of 20 tries).
WAITING_MAIN_THREAD = textwrap.dedent("""
    import os, signal, sys, threading, time
    from abs_graph.signal_stop import SignalStop
    with SignalStop() as stop:
        threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGTERM)).start()
        deadline = time.monotonic() + 5.0
        while not stop.event.wait({timeout}):
            if time.monotonic() > deadline:
                sys.exit("no signal arrived")
    print(stop.signum)
""")


@pytest.mark.graph
@pytest.mark.parametrize("timeout", [0, 0.001])
def test_a_signal_during_a_wait_on_the_flag_is_acted_on(timeout):
    child = subprocess.run([sys.executable, "-c", WAITING_MAIN_THREAD.format(timeout=timeout)],
                           capture_output=True, text=True, timeout=30)
    assert (child.returncode, child.stdout.strip()) == (0, str(int(signal.SIGTERM))), child.stderr


@pytest.mark.unit
def test_the_flag_wakes_a_waiter_in_another_thread_and_stays_set():
    flag = StopFlag()
    try:
        assert not flag.wait(0.01) and not flag.is_set()
        threading.Timer(0.1, flag.set).start()
        start = time.monotonic()
        assert flag.wait(10.0)
        assert time.monotonic() - start < 5.0
        flag.set()  # a second set neither blocks nor fills the pipe
        assert flag.wait(0) and flag.wait(None) and flag.is_set()
    finally:
        flag.close()


@pytest.mark.unit
def test_the_previous_handlers_come_back_on_exit():
    def mine(*_):
        pass

    previous = signal.signal(signal.SIGTERM, mine)
    try:
        with SignalStop():
            assert signal.getsignal(signal.SIGTERM) is not mine
            assert signal.getsignal(signal.SIGINT) is not signal.default_int_handler
        assert signal.getsignal(signal.SIGTERM) is mine
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGTERM, previous)
