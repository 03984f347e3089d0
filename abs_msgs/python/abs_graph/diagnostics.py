"""A node's ``/diagnostics``: one DiagnosticStatus per sim-time window of its counters.

Every node of the graph publishes one (docs/design.md §6): the window logic is
:class:`abs_graph.diagnostic_window.DiagnosticWindow`, this module only builds the messages.
The status is WARN when a warning counter grew in the window (the message names them), OK
otherwise; the key-value pairs are the node's counters and settings in the order it gives them.
"""

from __future__ import annotations

import math
from typing import Callable, Mapping, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

from abs_graph import stamps, topology
from abs_graph.diagnostic_window import DiagnosticWindow, WindowReport


#: The parameters of every node's diagnostics, rows as abs_graph.parameters.declare_parameters
#: takes them (diagnostics_period_s is tunable at run time).
DIAGNOSTICS_PARAMETERS = [
    ("diagnostics_period_s", 0.1, "sim time between two /diagnostics messages, s",
     (0.001, 60.0)),
    ("expected_diagnostics_subscribers", 0, "matched /diagnostics subscribers to wait for as "
     "well before starting (subscribing to the inputs; the plant: stepping), so that a recorder "
     "gets the first message too (run_stack: 1; 0: do not wait)", (0, 100)),
]


class DiagnosticsPublisher:
    """Publishes a node's diagnostics on ``/diagnostics`` every ``period_s`` of sim time.

    Args:
        node: the rclpy node (plain or lifecycle); it owns the publisher.
        qos: QoS profile of the publisher.
        lifecycle: create a lifecycle publisher (it publishes only while the node is active).
        title: what the status is about (``"<node name>: <title>"`` is its name).
        period_s: sim time between two messages, s.
        warn_counters: counters whose growth in a window makes it a warning.
        values: returns the node's counters and settings now (name -> int, float, bool, str).
        rates: counter -> key of its growth rate per second of sim time in the window, placed
            before the values.
        leading: constant pairs placed first (e.g. which law the node runs).
    """

    def __init__(self, node, qos, title: str, period_s: float, warn_counters: Sequence[str],
                 values: Callable[[], Mapping[str, object]],
                 rates: Mapping[str, str] | None = None,
                 leading: Mapping[str, object] | None = None, lifecycle: bool = False):
        self.node = node
        self.title = title
        self.values = values
        self.rates = dict(rates or {})
        self.leading = dict(leading or {})
        self.window = DiagnosticWindow(period_s, warn_counters)
        create = node.create_lifecycle_publisher if lifecycle else node.create_publisher
        self.publisher = create(DiagnosticArray, topology.DIAGNOSTICS.name, qos)
        self.last_stamp_ns: int | None = None

    def on_output(self, stamp_ns: int) -> None:
        """The node published an output stamped ``stamp_ns``: publish if the window is over."""
        self.last_stamp_ns = stamp_ns
        report = self.window.observe(stamp_ns, self.values)
        if report is not None:
            self._publish(report)

    def publish_now(self, stamp_ns: int | None = None) -> None:
        """Publish the window under way at once (at the end of a run), stamped ``stamp_ns``
        (default: the last output's stamp, 0 before any).
        """
        if stamp_ns is None:
            stamp_ns = self.last_stamp_ns or 0
        self._publish(self.window.close(stamp_ns, self.values()))

    def _publish(self, report: WindowReport) -> None:
        status = DiagnosticStatus()
        status.name = f"{self.node.get_name()}: {self.title}"
        status.hardware_id = self.node.get_fully_qualified_name()
        status.level = DiagnosticStatus.WARN if report.grown else DiagnosticStatus.OK
        status.message = ("anomalies in this window: " + ", ".join(report.grown)
                          if report.grown else "ok")
        pairs = {**self.leading,
                 **{key: report.rate_hz(counter) for counter, key in self.rates.items()},
                 **report.values}
        status.values = [KeyValue(key=key, value=format_value(value))
                         for key, value in pairs.items()]
        array = DiagnosticArray()
        array.header.stamp = stamps.ns_to_stamp(report.stamp_ns)
        array.status = [status]
        self.publisher.publish(array)


def format_value(value) -> str:
    """A diagnostics value as text: ``true``/``false``, floats exactly (``repr``), the rest
    with ``str``.
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    return str(value)
