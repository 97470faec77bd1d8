"""Declaring node parameters with full descriptors, and reading parameter trees.

Every flat parameter a dualarm node has carries a type, a description, a range where
one makes sense and ``read_only`` where a change after start-up could not take effect
(the control rate, the mode). rclpy then refuses an out-of-range or read-only change
through ``ros2 param set`` itself, with a reason.

The description, the scenario and the controller's gains come as parameter trees
(``description.arm1.urdf``, ...) that rcl loads from parameter files, as ros2_control
nodes take theirs: the node declares them from its overrides, reads each tree once at
start-up into a nested dict for the validator of its package, and refuses a later
change of one of them (READ_AT_START).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import PARAMETER_SEPARATOR_STRING, Parameter

from .config import unflatten
from .node_main import NodeConfigError, first_line

#: Why a change of a parameter tree at run time is refused.
READ_AT_START = "read at start-up; restart the node"
#: What every dualarm node passes to rclpy's Node: its overrides are declared as they
#: come, so that trees of names it cannot know in advance (the arms, the phases) arrive.
NODE_OPTIONS = {"automatically_declare_parameters_from_overrides": True}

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

    A node built with ``automatically_declare_parameters_from_overrides`` (so that it can
    read parameter trees of names it does not know in advance) already holds every
    override, declared without a descriptor: that declaration is replaced by this one,
    and rclpy gives the new one the override's value, checked against the descriptor.

    Raises:
        NodeConfigError: an override from the command line or a parameter file breaks
            the descriptor (rclpy's InvalidParameterValueException or
            InvalidParameterTypeException, naming the node and the parameter). Without an
            override rclpy's exception propagates: a default that breaks its own
            descriptor is a bug.
    """
    value = default if not isinstance(default, tuple) else list(default)
    overridden = node.has_parameter(name)
    if overridden:
        node.undeclare_parameter(name)
    try:
        param = node.declare_parameter(
            name, value, descriptor(default, description, read_only=read_only, low=low,
                                    high=high))
    except (InvalidParameterValueException, InvalidParameterTypeException) as exc:
        if not overridden:
            raise
        raise NodeConfigError(f"{node.get_name()}: parameter {name}: {first_line(exc)}"
                              ) from None
    return param.value


def declare_given(node: Node, name: str, kind: type, description: str, *, missing: str,
                  read_only: bool = False, low: float | None = None,
                  high: float | None = None) -> Any:
    """Declare a parameter that has no default: it must come from the node's overrides
    (a parameter file). Its descriptor takes the type ``kind``; rclpy checks the value
    given against it.

    Raises:
        NodeConfigError: it was not given; the message says so, then ``missing`` (how to).
    """
    if not node.has_parameter(name):
        raise NodeConfigError(f"{node.get_name()}: no {name} parameter: {missing}")
    return declare(node, name, kind(), description, read_only=read_only, low=low, high=high)


def _in_tree(name: str, root: str) -> bool:
    return name == root or name.startswith(root + PARAMETER_SEPARATOR_STRING)


def read_tree(node: Node, root: str, missing: str | None = None) -> Any:
    """What the node was given under ``root``: the parameter of that name, else every
    ``root.*`` parameter as a nested dict.

    Raises:
        NodeConfigError: none was given and ``missing`` (how to give them) is set;
            without ``missing`` the tree is optional and None is returned.
    """
    if node.has_parameter(root):
        return node.get_parameter(root).value
    flat = {name: param.value for name, param in node.get_parameters_by_prefix(root).items()}
    if not flat:
        if missing is None:
            return None
        raise NodeConfigError(f"{node.get_name()}: no {root}.* parameters: {missing}")
    return unflatten(flat)


def refuse_tree_changes(params: Sequence[Parameter], roots: Sequence[str]
                        ) -> SetParametersResult | None:
    """An on-set-parameters verdict: a change under any of ``roots`` is refused (the node
    built itself from those trees at start-up); None when no such name is in ``params``."""
    for param in params:
        if any(_in_tree(param.name, root) for root in roots):
            return SetParametersResult(successful=False,
                                       reason=f"{param.name}: {READ_AT_START}")
    return None


def config_source(node: Node) -> str:
    """What errors about a node's parameter trees name as their source."""
    return f"{node.get_fully_qualified_name()} parameters"
