"""The input watchdog of a node downstream of the plant: its inputs stopped, so it ends.

In one process tree run_stack notices a dead plant and stops the others; across a network link
(the plant on another host, the link down) nobody does, and the lockstep nodes would wait for
their next sample for ever.  With ``input_timeout_s`` > 0, a node that has received its first
input and then none for that long (wall time, on a steady clock: sim time stops with the plant)
logs which inputs went silent and ends with exit code 1.  0 (the node default) never ends it:
a node plugged into another stack may legitimately wait between runs.
"""

from __future__ import annotations

import time
from typing import Callable

from abs_graph.gating import steady_clock
from abs_graph.spin import LOST_PEER_ACK_TIMEOUT_S

#: Exit code of a node ended by its watchdog (a run error, as the plant's).
EXIT_INPUTS_LOST = 1

#: The parameter row every watched node declares (abs_graph.parameters tables).
INPUT_TIMEOUT_PARAMETER = (
    "input_timeout_s", 0.0, "wall time without any input, after the first one, that ends the "
    "node with exit code 1 (the plant or the link to it is gone; run_stack sets 5 s); 0: never",
    (0.0, 3600.0))


class InputWatchdog:
    """Watches a node's input topics; see the module docstring.

    Args:
        node: the rclpy node.
        timeout_s: wall time without input that ends the node, s (0: off).
        done: the node's ``done`` Future (abs_graph.spin.run_node); set to EXIT_INPUTS_LOST.
    """

    def __init__(self, node, timeout_s: float, done):
        self.node = node
        self.timeout_s = timeout_s
        self.done = done
        self.last_input: dict[str, float | None] = {}  # topic -> steady time of its last input
        #: The checking timer (None when off), for a lifecycle node to destroy on cleanup.
        self.timer = None
        if timeout_s > 0.0:
            self.timer = node.create_timer(min(0.1, timeout_s / 4), self._check,
                                           clock=steady_clock())

    def watch(self, topic: str, callback: Callable) -> Callable:
        """``callback`` wrapped so that each message on ``topic`` counts as input."""
        if self.timeout_s <= 0.0:
            return callback
        self.last_input.setdefault(topic, None)

        def watched(message):
            self.last_input[topic] = time.monotonic()
            callback(message)

        return watched

    def _check(self) -> None:
        heard = [t for t in self.last_input.values() if t is not None]
        if not heard or self.done.done():
            return  # nothing yet: the start-up is someone else's time-out
        silent_s = time.monotonic() - max(heard)
        if silent_s < self.timeout_s:
            return
        self.node.destroy_timer(self.timer)
        self.timer = None
        topics = ", ".join(sorted(self.last_input))
        self.node.get_logger().error(
            f"no input on {topics} for {silent_s:.1f} s (input_timeout_s = {self.timeout_s} s) "
            "after the last one: the plant or the link to it is gone; exiting with code "
            f"{EXIT_INPUTS_LOST}")
        self.node.exit_ack_timeout_s = LOST_PEER_ACK_TIMEOUT_S
        self.done.set_result(EXIT_INPUTS_LOST)
