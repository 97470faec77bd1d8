"""Fault messages built for the wire: rcl_interfaces ParameterEvents (faults.py reads them).

The node boundary of the fault codec: the scenario node sends its schedule and hand-set
faults with these; the simulator and the analysis decode them with faults.decode and
faults.schedule_phase, which need no ROS.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterValue

from dualarm_msgs_util.stamps import MAX_STAMP_NS, NS_PER_S, set_stamp, stamp_ns

from .faults import COUNT, INDEX, ONSET_NS, PHASE, ParameterType, state_parameters, value_type
from .scenario import Timeline, schedule_events

#: The latest onset a stamp holds (s). As a double it rounds up to 2**31 s exactly: an
#: onset up to it goes out as the latest stamp (MAX_STAMP_NS), so every time a /clock can
#: carry is an onset (2**31 - 1 s plus a fraction was refused and crashed /scenario).
MAX_ONSET_S = MAX_STAMP_NS / NS_PER_S




def _parameter(name: str, value: Any) -> Parameter:
    kind = value_type(name)
    v = ParameterValue(type=kind)
    if kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
        v.double_array_value = [float(x) for x in value]
    elif kind == ParameterType.PARAMETER_DOUBLE:
        v.double_value = float(value)
    elif kind == ParameterType.PARAMETER_INTEGER:
        v.integer_value = int(value)
    else:
        v.string_value = str(value)
    return Parameter(name=name, value=v)


def encode(onset_s: float, values: Mapping[str, Any], *, complete: bool, source: str,
           phase: str = "", index: int | None = None,
           count: int | None = None) -> ParameterEvent:
    """One fault message: `values` (parameter name -> value) in force from `onset_s`.

    Raises:
        ValueError: the onset is not a time a ROS stamp holds.
        ConfigError: a name is no fault parameter.
    """
    onset_ns = onset_stamp_ns(onset_s)
    params = [_parameter(n, v) for n, v in values.items()]
    if phase:
        params.append(_parameter(PHASE, phase))
    if index is not None:
        params += [_parameter(INDEX, index), _parameter(COUNT, count if count is not None else 0)]
    msg = ParameterEvent(node=source)
    set_stamp(msg.stamp, onset_ns)
    if complete:
        msg.new_parameters = params
    else:
        msg.changed_parameters = params
    return msg


def schedule_messages(timeline: Timeline, joints: Sequence[str], arms: Sequence[str],
                      source: str = "/scenario") -> list[ParameterEvent]:
    """The scenario node's schedule as fault messages, one per schedule event."""
    events = schedule_events(timeline)
    return [encode(t, state_parameters(s, joints, arms), complete=True, source=source,
                   phase=name, index=i, count=len(events))
            for i, (t, name, s) in enumerate(events)]


def schedule_message(messages: Sequence[ParameterEvent],
                     source: str = "/scenario") -> ParameterEvent:
    """The whole schedule (schedule_messages) as one message for /scenario/schedule: each
    message's parameters renamed "<index>.<name>", its stamp as "<index>.onset_ns". A
    depth-1 latched topic then gives a late joiner all of it, however long (on
    /scenario/faults the latched history keeps the last messages only)."""
    params: list[Parameter] = []
    for i, msg in enumerate(messages):
        params += [Parameter(name=f"{i}.{p.name}", value=p.value) for p in msg.new_parameters]
        params.append(Parameter(name=f"{i}.{ONSET_NS}", value=ParameterValue(
            type=ParameterType.PARAMETER_INTEGER, integer_value=stamp_ns(msg.stamp))))
    return ParameterEvent(node=source, new_parameters=params)


def onset_stamp_ns(onset_s: float) -> int:
    """The stamp (ns) of a fault onset: every time a builtin_interfaces/Time holds.

    Raises:
        ValueError: the onset is negative, not finite or later than any stamp holds.
    """
    if not 0.0 <= onset_s <= MAX_ONSET_S:
        raise ValueError(f"fault onset {onset_s!r} s is outside 0 .. "
                         f"{MAX_STAMP_NS // NS_PER_S}.{MAX_STAMP_NS % NS_PER_S:09d} s (the "
                         "times a ROS stamp holds)")
    return min(int(round(onset_s * NS_PER_S)), MAX_STAMP_NS)
