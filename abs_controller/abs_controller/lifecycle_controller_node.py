"""The managed (lifecycle) variant of the slip controller node: ``lifecycle_controller_node``.

An ``rclpy.lifecycle.LifecycleNode`` around the same :class:`~abs_controller.controller_node.
ControllerShell` as the plain node: ``on_configure`` reads the parameters (so cleanup -> set ->
configure takes the new values) and creates the stage, publishers and subscriptions,
``on_activate`` starts answering, ``on_deactivate`` stops (wheel states arriving while inactive
are not answered), ``on_cleanup`` destroys them.  The inputs are the plain node's
(``ControllerShell.inputs``: speed_estimate only with ``expected_speed_estimate_publishers`` >
0), and so are the speed choice and the speed probe (abs_controller.command_stage).  With
``autostart`` (default true) it configures and activates itself at start; otherwise drive it
through its ``<node>/change_state`` service.  ``run_status`` ends the process in any state.

Exit codes: 0 after run_status or a signal, 1 when the inputs stopped for ``input_timeout_s``
(``abs_graph.watchdog``; a configured node), 2 for a bad parameter.
"""

from __future__ import annotations

import sys

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.task import Future

from abs_controller.controller_node import (ControllerShell, NODE_NAME, PARAMETERS,
                                            TUNABLE_PARAMETERS, WAIT_TIMER_PERIOD_S)
from abs_controller.laws import build_command_stage
from abs_graph import topology
from abs_graph.gating import steady_clock, subscribe_when_matched
from abs_graph.parameters import ParameterTuner, declare_parameters, python_value, table_defaults
from abs_graph.qos import graph_qos
from abs_graph.spin import EXIT_OK, run_node
from abs_graph.watchdog import InputWatchdog
from abs_graph.wire import subscribe_samples
from abs_msgs.msg import BrakeCommand, RunStatus

_ALL_PARAMETERS = frozenset(row[0] for row in PARAMETERS)

LIFECYCLE_PARAMETERS = [
    ("autostart", True, "configure and activate at start (there is no lifecycle CLI here; "
     "false waits for transitions on the <node>/change_state service)", None),
]

#: Why a parameter outside TUNABLE_PARAMETERS is refused while the node is configured.
CONFIGURED_REASON = ("fixed while configured: deactivate and clean up, set it, configure again "
                     "(the node reads its parameters in on_configure)")


class LifecycleControllerNode(LifecycleNode):
    """The managed variant; see the module docstring for its transitions.

    Parameters: unconfigured, every parameter of PARAMETERS may be set (``autostart`` is
    read-only); ``on_configure`` reads them.  Configured (inactive or active), the
    TUNABLE_PARAMETERS change the running controller and the others are refused.
    """

    def __init__(self):
        super().__init__(NODE_NAME)
        values = declare_parameters(self, PARAMETERS)
        self.autostart = declare_parameters(self, LIFECYCLE_PARAMETERS,
                                            read_only_except=())["autostart"]
        # Reject bad parameters at start, not only at configure time.
        build_command_stage(values)
        self.tuner = ParameterTuner(self, values, table_defaults(PARAMETERS),
                                    tunable=_ALL_PARAMETERS, retune=None)
        self.done = Future()
        self.shell: ControllerShell | None = None
        self.active = False
        self._entities: list = []
        # run_status ends the process in any state, so it is not a managed entity.
        self.create_subscription(RunStatus, topology.RUN_STATUS.name, self.on_run_status,
                                 graph_qos())

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        values = {name: python_value(self.get_parameter(name).value, default)
                  for name, default in table_defaults(PARAMETERS).items()}
        try:
            stage = build_command_stage(values)
        except ValueError as error:
            self.get_logger().error(f"configure failed: {error}")
            return TransitionCallbackReturn.FAILURE
        qos = graph_qos()
        command_pub = self.create_lifecycle_publisher(BrakeCommand, topology.BRAKE_COMMAND.name,
                                                      qos)
        self.shell = shell = ControllerShell(self, stage, command_pub, qos, values, self.tuner,
                                             lifecycle=True)
        self.tuner.values = values
        self.tuner.tunable, self.tuner.retune = TUNABLE_PARAMETERS, shell.retune
        self.tuner.fixed_reason = CONFIGURED_REASON
        watchdog = InputWatchdog(self, values["input_timeout_s"], self.done)
        self._entities = [
            ("publisher", command_pub), ("publisher", shell.diagnostics.publisher),
            ("timer", self.create_timer(WAIT_TIMER_PERIOD_S,
                                        self._when_active(shell.on_wait_timer),
                                        clock=steady_clock())),
        ] + ([("timer", watchdog.timer)] if watchdog.timer is not None else [])

        def subscribe_inputs():
            if self.shell is not shell:
                return  # cleaned up (or configured again) before the output was matched
            self._entities += [
                ("subscription", subscribe_samples(
                    self, msg_class, topic,
                    watchdog.watch(topic, self._when_active(callback)), qos))
                for msg_class, topic, callback in shell.inputs(values)]

        subscribe_when_matched(
            self, [(command_pub, values["expected_subscribers"]),
                   (shell.diagnostics.publisher, values["expected_diagnostics_subscribers"])],
            subscribe_inputs)
        self.get_logger().info(f"configured: {values['controller_type']} slip controller")
        return TransitionCallbackReturn.SUCCESS

    def _when_active(self, callback):
        def guarded(*args):
            if self.active:
                callback(*args)
        return guarded

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)  # enables the lifecycle publishers
        self.active = result == TransitionCallbackReturn.SUCCESS
        self.get_logger().info("activated")
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.get_logger().info("deactivated: wheel states are not answered until activated")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._destroy_entities()
        self.get_logger().info("cleaned up")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self._destroy_entities()
        return TransitionCallbackReturn.SUCCESS

    def _destroy_entities(self) -> None:
        for kind, entity in self._entities:
            if kind == "publisher":
                self.destroy_lifecycle_publisher(entity)
            elif kind == "subscription":
                self.destroy_subscription(entity)
            else:
                self.destroy_timer(entity)
        self._entities = []
        self.shell = None
        self.tuner.tunable, self.tuner.retune = _ALL_PARAMETERS, None

    def on_run_status(self, msg: RunStatus) -> None:
        if self.shell is not None and self.active:
            self.shell.publish_final_diagnostics()
        self.get_logger().info(f"run_status received ({msg.detail}): exiting")
        if not self.done.done():
            self.done.set_result(EXIT_OK)


def _autostarted(node: LifecycleControllerNode) -> LifecycleControllerNode:
    if node.autostart:
        node.trigger_configure()
        node.trigger_activate()
    return node


def main(args=None) -> int:
    """Console script ``lifecycle_controller_node``."""
    return run_node(lambda: _autostarted(LifecycleControllerNode()), args, name=NODE_NAME)


if __name__ == "__main__":
    sys.exit(main())
