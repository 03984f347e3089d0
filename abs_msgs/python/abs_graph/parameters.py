"""Node parameters: declared with descriptors (description, type, range), and changed at run
time only where a change is safe.

One place for all nodes, so every parameter of the graph is self-documenting and range-checked,
and ``ros2 param set`` either takes effect or is refused with a reason -- never accepted and
ignored.  What a user tunes while a stack runs (gains, fallbacks, the diagnostics period) is
*tunable*; what shapes the graph or a run (the law, lockstep, match counts, the scenario, the
period) is declared ``read_only``.
"""

from __future__ import annotations

from typing import Callable, Collection

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                SetParametersResult)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

#: Why a parameter is read-only (shown by ``ros2 param describe``).
READ_ONLY_REASON = ("fixed at start: it shapes the graph, the run or the model; restart the node "
                    "with the new value")

#: A node's function that validates the candidate values of all its parameters (name -> value)
#: and returns the function that applies them; ValueError (its message the reason) refuses them.
Retune = Callable[[dict], Callable[[], None]]


def descriptor(default, description: str, value_range=None,
               read_only: bool = False) -> ParameterDescriptor:
    """ParameterDescriptor for ``default``'s type with an optional inclusive (low, high) range."""
    result = ParameterDescriptor(description=description, read_only=read_only)
    if read_only:
        result.additional_constraints = READ_ONLY_REASON
    if value_range is not None:
        low, high = value_range
        if isinstance(default, bool):
            raise TypeError("a bool parameter has no range")
        if isinstance(default, int):
            result.integer_range = [IntegerRange(from_value=int(low), to_value=int(high), step=0)]
        else:
            result.floating_point_range = [
                FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
    return result


def declare_parameters(node, table, read_only_except: Collection[str] | None = None) -> dict:
    """Declare every ``(name, default, description, range_or_None)`` of ``table`` on ``node``.

    Args:
        node: the rclpy node.
        table: the parameter rows.
        read_only_except: when given, every parameter not named in it is declared read-only
            (a start value from --params-file or -p still applies; ``ros2 param set`` is
            refused).  None: nothing is read-only (a node that decides itself, e.g. by its
            lifecycle state).

    Returns {name: value} with the values in effect (overrides from --params-file or -p applied).
    A value outside its range raises ValueError naming the parameter and the range, so a node
    refuses to start on a bad parameter instead of running with it.
    """
    values = {}
    for name, default, description, value_range in table:
        read_only = read_only_except is not None and name not in read_only_except
        try:
            parameter = node.declare_parameter(
                name, default, descriptor(default, description, value_range, read_only))
        except InvalidParameterValueException as error:
            raise ValueError(f"parameter '{name}': {error}") from error
        except InvalidParameterTypeException as error:
            raise ValueError(f"parameter '{name}' must be of type {type(default).__name__} "
                             f"(e.g. {default!r}): {error}") from error
        values[name] = python_value(parameter.value, default)
    return values


def python_value(value, default):
    """A parameter's value as the table's default has it: an int given for a float is a float,
    an array is a list.
    """
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(default, (list, tuple)):
        return list(value)
    return value


class ParameterTuner:
    """Applies ``ros2 param set`` on a running node: tunable parameters take effect, the others
    are refused with a reason.

    rclpy checks type, range and ``read_only`` first, with the descriptors of
    :func:`declare_parameters` -- the same checks as at start.  Then :meth:`validate` refuses
    any parameter not in ``tunable`` and calls ``retune`` with the node's values updated by the
    request: its ValueError refuses the whole request (atomic), its result is the function
    that applies it, called once rclpy has stored the new values.  Every applied change is
    logged and counted (:meth:`diagnostic_values`, for the node's ``/diagnostics``).

    Args:
        node: the rclpy node.
        values: the node's parameter values in effect (from :func:`declare_parameters`).
        defaults: name -> default of the table (the types a value is converted to).
        tunable: names that may change while the node runs.
        retune: the node's :data:`Retune`; None: a change only updates :attr:`values` (e.g. a
            lifecycle node that reads them when it configures).

    ``tunable``, ``retune`` and ``fixed_reason`` may be replaced while the node runs (a
    lifecycle transition).
    Parameters the table does not hold (``use_sim_time``) are left to rclpy.
    """

    def __init__(self, node, values: dict, defaults: dict, tunable: Collection[str],
                 retune: Retune | None):
        self.node = node
        self.values = dict(values)
        self.defaults = dict(defaults)
        self.tunable = frozenset(tunable)
        self.retune = retune
        #: The reason given for a parameter outside ``tunable``.
        self.fixed_reason = READ_ONLY_REASON
        self.changes = 0
        self.refusals = 0
        self.last_change = ""
        self._pending: tuple[dict, dict, Callable[[], None] | None] | None = None
        node.add_on_set_parameters_callback(self.validate)
        node.add_post_set_parameters_callback(self.apply)

    def validate(self, parameters) -> SetParametersResult:
        """rclpy's on-set callback: accept or refuse the request (nothing changes yet)."""
        self._pending = None
        changed = {p.name: python_value(p.value, self.defaults[p.name])
                   for p in parameters if p.name in self.defaults}
        if not changed:
            return SetParametersResult(successful=True)
        fixed = sorted(name for name in changed if name not in self.tunable)
        if fixed:
            return self._refuse(f"{', '.join(fixed)}: {self.fixed_reason}")
        candidate = {**self.values, **changed}
        try:
            apply = self.retune(candidate) if self.retune is not None else None
        except ValueError as error:
            return self._refuse(f"{', '.join(sorted(changed))}: {error}")
        self._pending = (changed, candidate, apply)
        return SetParametersResult(successful=True)

    def apply(self, parameters) -> None:
        """rclpy's post-set callback: apply what :meth:`validate` accepted for these."""
        pending, self._pending = self._pending, None
        if pending is None:
            return
        changed, candidate, apply = pending
        stored = {p.name: python_value(p.value, self.defaults[p.name])
                  for p in parameters if p.name in self.defaults}
        if stored != changed:
            return  # another callback refused the request after ours accepted it
        if apply is not None:
            apply()
        self.values = candidate
        self.changes += 1
        self.last_change = ", ".join(f"{name}={value!r}" for name, value in changed.items())
        self.node.get_logger().info(f"parameter change applied: {self.last_change}")

    def _refuse(self, reason: str) -> SetParametersResult:
        self.refusals += 1
        self.node.get_logger().warning(f"parameter change refused: {reason}")
        return SetParametersResult(successful=False, reason=reason)

    def diagnostic_values(self) -> dict:
        """Counters for ``/diagnostics``: applied changes, the last one, and the requests this
        tuner refused (rclpy's own type, range and read-only refusals never reach it).
        """
        return {"parameter_changes": self.changes, "parameter_refusals": self.refusals,
                "last_parameter_change": self.last_change}


def table_defaults(table) -> dict:
    """name -> default of every row of a parameter table."""
    return {row[0]: row[1] for row in table}
