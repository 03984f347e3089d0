"""abs_graph.signal_stop.SignalStop: the first SIGINT/SIGTERM stops, a burst cannot deadlock it."""

import os
import signal

import pytest

from abs_graph.signal_stop import SignalStop


class BurstingEvent:
    """Stands in for the stop Event: in the middle of set() -- where Event.set holds its lock --
    the process signals itself again, as a dying multi-threaded parent's pdeathsig burst does."""

    def __init__(self):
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
        self.depth -= 1


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_the_first_signal_sets_the_event_and_is_recorded(signum):
    with SignalStop() as stop:
        assert not stop.event.is_set() and stop.signum is None
        os.kill(os.getpid(), signum)
        for _ in range(1000):
            pass
        assert stop.event.is_set()
        assert stop.signum == signum


def test_a_later_signal_changes_nothing():
    with SignalStop() as stop:
        os.kill(os.getpid(), signal.SIGTERM)
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):
            pass
        assert stop.signum == signal.SIGTERM


def test_a_signal_inside_the_first_handler_does_not_reenter_it():
    with SignalStop() as stop:
        stop.event = BurstingEvent()
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):
            pass
        assert (stop.event.calls, stop.event.deepest) == (1, 1)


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
