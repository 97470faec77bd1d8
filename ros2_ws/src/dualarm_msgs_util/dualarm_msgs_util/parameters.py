"""Declaring node parameters with full descriptors, the way rclpy documents them.

Every parameter a dualarm node has carries a type, a description, a range where one
makes sense and ``read_only`` where a change after start-up could not take effect
(a file the node has already loaded, the control rate). rclpy then refuses an
out-of-range or read-only change through ``ros2 param set`` itself, with a reason.
"""

from __future__ import annotations

import math
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.node import Node

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


def descriptor(default: Any, description: str, *, read_only: bool = False,
               low: float | None = None, high: float | None = None) -> ParameterDescriptor:
    """A ParameterDescriptor for a parameter whose default is ``default``.

    ``low``/``high`` (inclusive) become rclpy's floating-point or integer range; a
    missing side is unbounded. Lists take their element type from the first entry.
    """
    kind = type(default)
    if isinstance(default, list | tuple):
        element = type(default[0]) if default else str
        kind_id = {float: ParameterType.PARAMETER_DOUBLE_ARRAY,
                   int: ParameterType.PARAMETER_INTEGER_ARRAY,
                   bool: ParameterType.PARAMETER_BOOL_ARRAY,
                   str: ParameterType.PARAMETER_STRING_ARRAY}[element]
    else:
        kind_id = _TYPES[kind]
    out = ParameterDescriptor(type=kind_id, description=description, read_only=read_only)
    if low is not None or high is not None:
        if kind is int:
            out.integer_range = [IntegerRange(
                from_value=int(low if low is not None else -(2**63)),
                to_value=int(high if high is not None else 2**63 - 1), step=0)]
        else:
            out.floating_point_range = [FloatingPointRange(
                from_value=float(low if low is not None else -math.inf),
                to_value=float(high if high is not None else math.inf), step=0.0)]
    return out


def declare(node: Node, name: str, default: Any, description: str, *,
            read_only: bool = False, low: float | None = None,
            high: float | None = None) -> Any:
    """Declare one parameter with its descriptor and return its (possibly overridden) value.

    Raises rclpy's InvalidParameterValueException / InvalidParameterTypeException when
    an override from the command line or a parameter file breaks the descriptor.
    """
    value = default if not isinstance(default, tuple) else list(default)
    param = node.declare_parameter(
        name, value, descriptor(default, description, read_only=read_only, low=low, high=high))
    return param.value
