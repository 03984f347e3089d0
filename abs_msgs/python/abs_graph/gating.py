"""Start-up gating of a node's inputs on its output being matched (DESIGN.md §6).

A reliable, volatile writer only delivers to readers it has already matched, and matching is
asynchronous.  So a node subscribes to its inputs only once its output publisher has matched the
expected readers; the plant in turn waits for its wheel_state readers before the first step.
The chain controller -> mapping -> estimator -> plant therefore starts only when every hop is
matched, and no first message is lost to discovery.
"""

from __future__ import annotations

from typing import Callable

#: Poll period of the matched count, s (wall time; start-up only).
POLL_S = 0.005

EXPECTED_SUBSCRIBERS_DESCRIPTION = (
    "matched subscribers of this node's output topic to wait for before subscribing to its "
    "inputs (1: the next node; 2 with a recorder; 0: do not wait)")


def subscribe_when_matched(node, publisher, expected_subscribers: int,
                           subscribe: Callable[[], None]) -> None:
    """Call ``subscribe()`` once ``publisher`` has >= ``expected_subscribers`` matched
    subscriptions (at once for 0).  Polls on a wall timer that is destroyed afterwards."""
    if expected_subscribers <= 0:
        subscribe()
        return
    timer = None

    def check():
        if publisher.get_subscription_count() >= expected_subscribers:
            node.destroy_timer(timer)
            node.get_logger().info(
                f"{publisher.topic_name}: {expected_subscribers} subscriber(s) matched; "
                "subscribing to the inputs")
            subscribe()

    timer = node.create_timer(POLL_S, check)
