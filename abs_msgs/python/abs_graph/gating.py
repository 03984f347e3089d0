"""Start-up gating of a node's inputs on its output being matched (docs/design.md §6).

A reliable, volatile writer only delivers to readers it has already matched, and matching is
asynchronous.  So a node subscribes to its inputs only once its output publisher has matched the
expected readers; the plant in turn waits for its wheel_state readers before the first step.
The chain controller -> mapping -> estimator -> plant therefore starts only when every hop is
matched, and no first message is lost to discovery.

Every timer that decides start-up, a watchdog, a re-send or a time-out runs on
:func:`steady_clock`, never on the node's clock: with ``use_sim_time:=true`` the node's clock is
``/clock``, which does not move before the simulator's first tick (a simulator that starts its
clock once the graph is matched -- as the plant does -- would wait forever) and stands still
whenever the simulator waits for an answer.
"""

from __future__ import annotations

from typing import Callable, Sequence

from rclpy.clock import Clock, ClockType

#: Poll period of the matched count, s (steady wall time; start-up only).
POLL_S = 0.005


def steady_clock() -> Clock:
    """A steady (monotonic wall) clock, whatever ``use_sim_time`` says.

    For ``node.create_timer(period, callback, clock=steady_clock())``.
    """
    return Clock(clock_type=ClockType.STEADY_TIME)


EXPECTED_SUBSCRIBERS_DESCRIPTION = (
    "matched subscribers of this node's output topic to wait for before subscribing to its "
    "inputs (1: the next node; 2 with a recorder; 0: do not wait)")


def subscribe_when_matched(node, expectations: Sequence[tuple[object, int]],
                           subscribe: Callable[[], None]) -> None:
    """Call ``subscribe()`` once every ``(publisher, expected_subscribers)`` of ``expectations``
    has that many matched subscriptions (counts <= 0 need nothing; at once if none needs any).
    Polls on a steady-clock timer (not sim time: ``/clock`` may start only once this node is
    matched) that is destroyed afterwards.
    """
    waiting = [(publisher, count) for publisher, count in expectations if count > 0]
    if not waiting:
        subscribe()
        return
    timer = None

    def check():
        if all(publisher.get_subscription_count() >= count for publisher, count in waiting):
            node.destroy_timer(timer)
            node.get_logger().info(", ".join(
                f"{publisher.topic_name}: {count} subscriber(s) matched"
                for publisher, count in waiting) + "; subscribing to the inputs")
            subscribe()

    timer = node.create_timer(POLL_S, check, clock=steady_clock())
