"""Declaring node parameters with descriptors: description, type and range (one place for all
nodes, so every parameter of the graph is self-documenting and range-checked)."""

from __future__ import annotations

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException


def descriptor(default, description: str, value_range=None) -> ParameterDescriptor:
    """ParameterDescriptor for ``default``'s type with an optional inclusive (low, high) range."""
    result = ParameterDescriptor(description=description)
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


def declare_parameters(node, table) -> dict:
    """Declare every ``(name, default, description, range_or_None)`` of ``table`` on ``node``.

    Returns {name: value} with the values in effect (overrides from --params-file or -p applied).
    A value outside its range raises ValueError naming the parameter and the range, so a node
    refuses to start on a bad parameter instead of running with it.
    """
    values = {}
    for name, default, description, value_range in table:
        try:
            parameter = node.declare_parameter(name, default,
                                               descriptor(default, description, value_range))
        except InvalidParameterValueException as error:
            raise ValueError(f"parameter '{name}': {error}") from error
        except InvalidParameterTypeException as error:
            raise ValueError(f"parameter '{name}' must be of type {type(default).__name__} "
                             f"(e.g. {default!r}): {error}") from error
        value = parameter.value
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        values[name] = value
    return values
