"""Fault messages on /scenario/faults: ParameterEvents named as /scenario's parameters.

`stamp` is the onset (sim time), `node` the sender. A complete fault state (a phase of the
schedule) travels in `new_parameters` and replaces the state in force, starting from no
fault; a partial one (a value set by hand) in `changed_parameters` changes only what it
names. Schedule messages also carry `schedule.phase`, `schedule.index` and
`schedule.count`; the whole schedule also travels as one message on /scenario/schedule
(fault_messages.schedule_message), for late joiners. Every message is validated on
receipt with the scenario file's rules, sizes first; a refusal (FaultMessageError) names
the field and says which of a fixed set of kinds it is.

Pure: decoding reads any object shaped like a ParameterEvent (rclpy's, or rosbags' from a
bag), so the plant, the timeline and the analysis run without ROS installed; the
messages are built at the node boundary (fault_messages.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dualarm_msgs_util.config import ConfigError, Fields, unflatten
from dualarm_msgs_util.stamps import MAX_STAMP_NS, NS_PER_S, ns_to_s, stamp_ns

from .scenario import (
    MAX_PHASES,
    FaultState,
    Timeline,
    apply_fault_fields,
    healthy_faults,
    schedule_events,
)


class ParameterType:
    """The values of rcl_interfaces/msg/ParameterType (fixed by the message definition), so
    that the decoding here reads rclpy and rosbags messages alike without ROS installed;
    fault_messages.py builds the messages at the node boundary."""

    PARAMETER_NOT_SET = 0
    PARAMETER_BOOL = 1
    PARAMETER_INTEGER = 2
    PARAMETER_DOUBLE = 3
    PARAMETER_STRING = 4
    PARAMETER_BYTE_ARRAY = 5
    PARAMETER_BOOL_ARRAY = 6
    PARAMETER_INTEGER_ARRAY = 7
    PARAMETER_DOUBLE_ARRAY = 8
    PARAMETER_STRING_ARRAY = 9


SOURCE = "/scenario/faults"
#: The whole schedule in one message (schedule_message), for late joiners.
SCHEDULE_SOURCE = "/scenario/schedule"
#: In that message, message i's parameters are named "<i>.<name>"; its onset (its stamp,
#: ns) is "<i>.onset_ns".
ONSET_NS = "onset_ns"
FAULT_KINDS = ("direction", "friction", "wrench", "mass_scale")
PHASE, INDEX, COUNT = "schedule.phase", "schedule.index", "schedule.count"
#: The most messages a scenario schedule may have: the longest a scenario's can be (see
#: scenario.MAX_PHASES). Each is remembered by its index, so a hostile "schedule" of
#: endless indices would grow without bound.
MAX_SCHEDULE_MESSAGES = 2 * MAX_PHASES + 1
#: Parameters a fault message can name at most, each once (a name twice is refused): per
#: joint its direction gain and three friction fields, per arm its force, torque and mass
#: scale, and the three schedule fields. A longer message is refused before any is read.
PARAMETERS_PER_JOINT = 4
PARAMETERS_PER_ARM = 3
SCHEDULE_FIELDS = (PHASE, INDEX, COUNT)
#: A wrench's force or torque: 3 components. A longer array is refused before it is read
#: (reading and checking a 1e6-element one took 0.67 s of the simulator's loop).
WRENCH_COMPONENTS = 3
#: Why a fault message is refused: a fixed set (throttle keys, counts), so that one reason
#: never hides another in the log and no key is built from the input.
REFUSAL_KINDS = ("stamp", "shape", "size", "unknown parameter", "type", "schedule fields",
                 "value")
_EXPECTED_NAMES = ("direction.<joint>, friction.<joint>.<field>, wrench.<arm>.force_n|torque_nm, "
                   f"mass_scale.<arm>, {PHASE}, {INDEX}, {COUNT}")
_TYPE_NAMES = {
    ParameterType.PARAMETER_NOT_SET: "no value", ParameterType.PARAMETER_BOOL: "a bool",
    ParameterType.PARAMETER_INTEGER: "an integer", ParameterType.PARAMETER_DOUBLE: "a double",
    ParameterType.PARAMETER_STRING: "a string", ParameterType.PARAMETER_BYTE_ARRAY: "a byte array",
    ParameterType.PARAMETER_BOOL_ARRAY: "a bool array",
    ParameterType.PARAMETER_INTEGER_ARRAY: "an integer array",
    ParameterType.PARAMETER_DOUBLE_ARRAY: "a double array",
    ParameterType.PARAMETER_STRING_ARRAY: "a string array",
}
#: How to read a value of each type a fault message uses (rclpy or rosbags messages).
_READ_VALUE = {
    ParameterType.PARAMETER_DOUBLE: lambda v: float(v.double_value),
    ParameterType.PARAMETER_DOUBLE_ARRAY: lambda v: [float(x) for x in v.double_array_value],
    ParameterType.PARAMETER_INTEGER: lambda v: int(v.integer_value),
    ParameterType.PARAMETER_STRING: lambda v: str(v.string_value),
}


class FaultMessageError(ConfigError):
    """A refused fault message: the ConfigError naming its topic and field, and `kind`,
    one of REFUSAL_KINDS."""

    def __init__(self, kind: str, field: str, message: str, source: str = SOURCE) -> None:
        super().__init__(source, field, message)
        self.kind = kind


@dataclass(frozen=True)
class _Stamp:
    sec: int
    nanosec: int


@dataclass(frozen=True)
class _Named:
    name: str
    value: Any


@dataclass(frozen=True)
class _Event:
    """One message of a one-message schedule, as a ParameterEvent reads (duck typed, as a
    rosbags message is): its parameters, names unprefixed, and its onset as its stamp."""

    node: str
    stamp: _Stamp
    new_parameters: list[_Named]
    changed_parameters: tuple = ()
    deleted_parameters: tuple = ()


def max_parameters(n_joints: int, n_arms: int) -> int:
    """The most parameters a fault message for this robot can name."""
    return (PARAMETERS_PER_JOINT * n_joints + PARAMETERS_PER_ARM * n_arms
            + len(SCHEDULE_FIELDS))


@dataclass(frozen=True)
class FaultMessage:
    """A validated fault message: the state it puts in force from `onset_s`."""

    onset_s: float
    state: FaultState
    complete: bool
    source: str = ""
    phase: str = ""
    index: int | None = None
    count: int | None = None


@dataclass(frozen=True)
class SchedulePhase:
    """One message of a scenario's schedule as the analysis reads it, without the model."""

    onset_s: float
    phase: str  # "": the defaults, between phases
    index: int
    count: int
    direction_gains: dict[str, float]  # by joint, as sent (complete messages name all)
    arms: tuple[str, ...]  # the arms its wrenches name


def value_type(name: str) -> int:
    """The ParameterType a fault message's parameter `name` must have.

    Raises:
        FaultMessageError: `name` is no fault parameter of /scenario nor a schedule field.
    """
    if name in (INDEX, COUNT):
        return ParameterType.PARAMETER_INTEGER
    if name == PHASE:
        return ParameterType.PARAMETER_STRING
    kind, *rest = name.split(".")
    parts = 1 if kind in ("direction", "mass_scale") else 2
    if kind in FAULT_KINDS and len(rest) == parts and all(rest):
        return (ParameterType.PARAMETER_DOUBLE_ARRAY if kind == "wrench"
                else ParameterType.PARAMETER_DOUBLE)
    raise FaultMessageError("unknown parameter", name,
                            f"unknown fault parameter (expected {_EXPECTED_NAMES})")


def state_parameters(state: FaultState, joints: Sequence[str],
                     arms: Sequence[str]) -> dict[str, float | list[float]]:
    """Every parameter of a fault state, by name; a NaN mass scale (the description's own)
    is left out, as a complete message starts from no fault."""
    out: dict[str, float | list[float]] = {}
    for i, joint in enumerate(joints):
        out[f"direction.{joint}"] = float(state.direction_gain[i])
        out[f"friction.{joint}.viscous_nm_s_rad"] = float(state.viscous_nm_s_rad[i])
        out[f"friction.{joint}.coulomb_nm"] = float(state.coulomb_nm[i])
        out[f"friction.{joint}.epsilon_rad_s"] = float(state.epsilon_rad_s[i])
    for i, arm in enumerate(arms):
        out[f"wrench.{arm}.force_n"] = [float(x) for x in state.wrench_world[i, :3]]
        out[f"wrench.{arm}.torque_nm"] = [float(x) for x in state.wrench_world[i, 3:]]
        if not math.isnan(state.mass_scale[i]):
            out[f"mass_scale.{arm}"] = float(state.mass_scale[i])
    return out


def apply_parameters(values: Mapping[str, Any], base: FaultState, joints: Sequence[str],
                     arms: Sequence[str], source: str = SOURCE) -> FaultState:
    """`base` changed by fault parameters (name -> value), with the scenario file's rules.

    Raises:
        ConfigError: naming the parameter that is unknown or out of range.
    """
    for name in values:
        value_type(name)
    fields = Fields(unflatten({n: _plain(v) for n, v in values.items()}), source)
    return apply_fault_fields(fields, base, list(joints), list(arms))


def _plain(value: Any) -> Any:
    """A parameter value as the scenario rules read it (rclpy keeps arrays as array('d'))."""
    return value if isinstance(value, (str, int, float)) else list(value)


def _schedule_error(exc: FaultMessageError, index: int) -> FaultMessageError:
    """An error in message `index` of a one-message schedule, named as its field there."""
    field = f"{index}.{exc.field}" if exc.field else str(index)
    return FaultMessageError(exc.kind, field, exc.message, SCHEDULE_SOURCE)


def split_schedule(msg: Any, limit: int | None = None) -> list[tuple[int, _Event]]:
    """The messages a one-message schedule carries, by index, each as its
    /scenario/faults message reads; sizes and names are checked before any value is read
    (the values are the caller's to decode: decode, schedule_phase).

    Raises:
        FaultMessageError: naming /scenario/schedule and the field (a message's
            "<index>.<name>") of a malformed message.
    """
    def error(kind: str, field: str, message: str) -> FaultMessageError:
        return FaultMessageError(kind, field, message, SCHEDULE_SOURCE)

    if len(msg.changed_parameters) or len(msg.deleted_parameters):
        raise error("shape", "", "a schedule is whole: its messages in new_parameters only")
    params = msg.new_parameters
    if limit is not None and len(params) > MAX_SCHEDULE_MESSAGES * (limit + 1):
        raise error("size", "new_parameters", f"{len(params)} parameters; a schedule names "
                    f"at most {MAX_SCHEDULE_MESSAGES * (limit + 1)} ({MAX_SCHEDULE_MESSAGES} "
                    f"messages of at most {limit} parameters and an onset)")
    groups: dict[int, list[_Named]] = {}
    onsets: dict[int, Any] = {}
    for p in params:
        head, _, name = p.name.partition(".")
        if not (name and head.isascii() and head.isdigit() and str(int(head)) == head):
            raise error("unknown parameter", p.name, "expected <index>.<fault parameter> or "
                        f"<index>.{ONSET_NS}")
        index = int(head)
        if index >= MAX_SCHEDULE_MESSAGES:
            raise error("schedule fields", p.name, f"a schedule of at most "
                        f"{MAX_SCHEDULE_MESSAGES} messages: index {index}")
        if name == ONSET_NS:
            if index in onsets:
                raise error("shape", p.name, "named twice in one message")
            onsets[index] = p.value
        else:
            groups.setdefault(index, []).append(_Named(name, p.value))
    if not groups:
        raise error("shape", "", "no parameters: a schedule names its messages")
    out = []
    for index in sorted(groups):
        value = onsets.get(index)
        if value is None or value.type != ParameterType.PARAMETER_INTEGER:
            raise error("stamp", f"{index}.{ONSET_NS}", "expected an integer onset (ns)")
        if not 0 <= value.integer_value <= MAX_STAMP_NS:
            raise error("stamp", f"{index}.{ONSET_NS}", f"expected a sim time of 0 .. "
                        f"{MAX_STAMP_NS} ns, got {value.integer_value}")
        out.append((index, _Event(str(msg.node), _Stamp(*divmod(value.integer_value, NS_PER_S)),
                                  groups[index])))
    if set(onsets) - set(groups):
        raise error("shape", f"{min(set(onsets) - set(groups))}.{ONSET_NS}",
                    "an onset of no message")
    return out


def _check_whole(indices: Sequence[int | None], counts: Sequence[int | None]) -> None:
    """A one-message schedule holds messages 0 .. count - 1, each naming its own index."""
    for i, (index, count) in enumerate(zip(indices, counts, strict=True)):
        if index is None:
            raise FaultMessageError("schedule fields", f"{i}.{INDEX}", "every message of a "
                                    f"schedule names its {INDEX} and {COUNT}", SCHEDULE_SOURCE)
        if index != i or count != len(indices):
            raise FaultMessageError("schedule fields", f"{i}.{INDEX}", f"a whole schedule: "
                                    f"messages 0 .. {COUNT} - 1 each at its own index, got "
                                    f"index {index} of {count} at position {i} of "
                                    f"{len(indices)}", SCHEDULE_SOURCE)


def decode_schedule(msg: Any, joints: Sequence[str], arms: Sequence[str]
                    ) -> list[FaultMessage]:
    """Validate a one-message schedule: every message it carries with the rules of
    /scenario/faults (decode), and the whole of it (each index once, count messages).

    Raises:
        FaultMessageError: naming /scenario/schedule and the field ("<index>.<name>").
    """
    out = []
    for index, event in split_schedule(msg, max_parameters(len(joints), len(arms))):
        try:
            out.append(decode(event, healthy_faults(len(joints), len(arms)), joints, arms))
        except FaultMessageError as exc:
            raise _schedule_error(exc, index) from None
    _check_whole([f.index for f in out], [f.count for f in out])
    return out


def schedule_phases(timeline: Timeline, joints: Sequence[str],
                    arms: Sequence[str]) -> list[SchedulePhase]:
    """The schedule as the analysis reads it, straight from the timeline: what
    schedule_phase decodes from each of schedule_messages, with the onsets unrounded."""
    events = schedule_events(timeline)
    return [SchedulePhase(t, name, i, len(events),
                          {j: float(g) for j, g in zip(joints, s.direction_gain, strict=True)},
                          tuple(arms))
            for i, (t, name, s) in enumerate(events)]


def _onset_s(msg: Any) -> float:
    if msg.stamp.sec < 0 or msg.stamp.nanosec >= NS_PER_S:
        raise FaultMessageError("stamp", "stamp", f"expected a sim time >= 0, got sec = "
                          f"{msg.stamp.sec}, nanosec = {msg.stamp.nanosec}")
    return ns_to_s(stamp_ns(msg.stamp))


def _values(params: Sequence[Any]) -> dict[str, Any]:
    """Name -> value of a message's parameters, each of the type its name asks for; an
    array's length is checked before it is read."""
    out: dict[str, Any] = {}
    for p in params:
        if p.name in out:
            raise FaultMessageError("shape", p.name, "named twice in one message")
        kind = value_type(p.name)
        if p.value.type != kind:
            got = _TYPE_NAMES.get(p.value.type, f"type {p.value.type}")
            raise FaultMessageError("type", p.name, f"expected {_TYPE_NAMES[kind]}, got {got}")
        if (kind == ParameterType.PARAMETER_DOUBLE_ARRAY
                and len(p.value.double_array_value) != WRENCH_COMPONENTS):
            raise FaultMessageError("size", p.name, f"expected {WRENCH_COMPONENTS} numbers, "
                                    f"got {len(p.value.double_array_value)}")
        out[p.name] = _READ_VALUE[kind](p.value)
    return out


def _parts(msg: Any, limit: int | None = None
           ) -> tuple[bool, dict[str, Any], dict[str, Any]]:
    """(complete, fault values, schedule fields) of a message, types and shape checked;
    more than `limit` parameters are refused before any is read."""
    if len(msg.deleted_parameters):
        raise FaultMessageError("shape", "deleted_parameters",
                                "a fault is never deleted (set its healthy value instead)")
    if len(msg.new_parameters) and len(msg.changed_parameters):
        raise FaultMessageError("shape", "", "both new_parameters (a complete state) and "
                                "changed_parameters (a partial one): send one of them")
    complete = bool(len(msg.new_parameters))
    params = msg.new_parameters if complete else msg.changed_parameters
    if limit is not None and len(params) > limit:
        raise FaultMessageError("size", "new_parameters" if complete else "changed_parameters",
                                f"{len(params)} parameters; a fault message names at most "
                                f"{limit} (each fault parameter once)")
    values = _values(params)
    if not values:
        raise FaultMessageError("shape", "", "no parameters: a fault message names what it "
                                "sets")
    schedule = {k: values.pop(k) for k in SCHEDULE_FIELDS if k in values}
    index, count = schedule.get(INDEX), schedule.get(COUNT)
    if (index is None) != (count is None):
        raise FaultMessageError("schedule fields", INDEX if index is None else COUNT,
                                f"{INDEX} and {COUNT} go together")
    if index is not None and not 0 <= index < count:
        raise FaultMessageError("schedule fields", INDEX,
                                f"expected 0 <= index < count, got {index} / {count}")
    if count is not None and count > MAX_SCHEDULE_MESSAGES:
        raise FaultMessageError("schedule fields", COUNT, f"a schedule of at most "
                                f"{MAX_SCHEDULE_MESSAGES} messages, got {count}")
    return complete, values, schedule


def decode(msg: Any, current: FaultState | Callable[[float], FaultState],
           joints: Sequence[str], arms: Sequence[str]) -> FaultMessage:
    """Validate a fault message; FaultMessageError names the offending field and says
    which kind of refusal it is. Sizes are checked first: a huge message costs
    microseconds.

    A complete message starts from no fault at all (healthy_faults), a partial one from
    `current`: a state, or a function of the onset giving the state then in force (the
    simulator: the last pending message due by then, so back-to-back changes add up).
    """
    onset_s = _onset_s(msg)
    complete, values, schedule = _parts(msg, max_parameters(len(joints), len(arms)))
    if complete:
        base = healthy_faults(len(joints), len(arms))
    else:
        base = current(onset_s) if callable(current) else current
    try:
        state = apply_parameters(values, base, joints, arms)
    except FaultMessageError:
        raise
    except ConfigError as exc:  # the scenario file's rules: a value out of range, ...
        raise FaultMessageError("value", exc.field, exc.message) from None
    return FaultMessage(onset_s, state, complete, msg.node, schedule.get(PHASE, ""),
                        schedule.get(INDEX), schedule.get(COUNT))


def schedule_phases_of(msg: Any) -> list[SchedulePhase]:
    """The phases of a one-message schedule (rclpy or rosbags), for the analysis: each
    message read as schedule_phase reads it.

    Raises:
        FaultMessageError: naming /scenario/schedule and the field of a malformed one.
    """
    out = []
    for index, event in split_schedule(msg):
        try:
            phase = schedule_phase(event)
        except FaultMessageError as exc:
            raise _schedule_error(exc, index) from None
        out.append(phase)
    _check_whole([p.index if p else None for p in out], [p.count if p else None for p in out])
    return [p for p in out if p is not None]


def schedule_phase(msg: Any) -> SchedulePhase | None:
    """A schedule message's phase (None for any other fault message), for the analysis.

    Takes an rclpy or a rosbags ParameterEvent. Checks types and names, not the values
    against a model (the simulator did that).

    Raises:
        FaultMessageError: naming the field of a malformed message.
    """
    onset_s = _onset_s(msg)
    _, values, schedule = _parts(msg)
    if INDEX not in schedule:
        return None
    gains = {n.partition(".")[2]: float(v) for n, v in values.items()
             if n.startswith("direction.")}
    arms = tuple(dict.fromkeys(n.split(".")[1] for n in values if n.startswith("wrench.")))
    return SchedulePhase(onset_s, schedule.get(PHASE, ""), schedule[INDEX], schedule[COUNT],
                         gains, arms)
