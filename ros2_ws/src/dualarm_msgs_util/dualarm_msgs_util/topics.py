"""The graph's topic contract: names, ROS 2 types and QoS, in one place.

Every node, the recorder, the replayer and the report take names from here, so a
rename cannot leave one of them behind. Types are standard ROS 2 messages only
(common_interfaces, and rcl_interfaces' ParameterEvent for faults).
"""

from __future__ import annotations

import functools
import importlib
import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from .errors import ConfigError


@dataclass(frozen=True)
class TopicSpec:
    name: str
    ros_type: str
    qos: QoSProfile
    doc: str


#: Lockstep needs every sample: reliable, and deep enough that a reader busy for a while
#: loses nothing (a keep-last writer drops what its readers have not acknowledged when
#: its history is full): 1000 samples are 10 s of a 100 Hz stream.
QOS_STREAM = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST, durability=DurabilityPolicy.VOLATILE)
#: Fault messages: late joiners (a simulator started later, the recorder) get the last
#: 100 of them (a schedule may be longer: SCHEDULE carries all of it).
QOS_FAULTS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The whole schedule in one message: the latest is all a late joiner needs.
QOS_SCHEDULE = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                          history=HistoryPolicy.KEEP_LAST,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Our /clock writer is reliable so lockstep runs are deterministic; ROS 2 readers
#: (best effort) still match it.
QOS_CLOCK_WRITER = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE,
                              history=HistoryPolicy.KEEP_LAST,
                              durability=DurabilityPolicy.VOLATILE)
#: ros2_control's effort controllers use the system default: reliable, keep-last 1.
QOS_ROS2_CONTROL = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                              history=HistoryPolicy.KEEP_LAST,
                              durability=DurabilityPolicy.VOLATILE)

CLOCK = TopicSpec("/clock", "rosgraph_msgs/msg/Clock", QOS_CLOCK_WRITER,
                  "simulation time, published by the simulator before each state")
JOINT_STATES = TopicSpec(
    "/joint_states", "sensor_msgs/msg/JointState", QOS_STREAM,
    "q (rad), dq (rad/s), effort = torque the drive applied over the period before the "
    "stamp, after saturation: the command or the safe action's (N*m); stamped with sim time")
EFFORT_COMMANDS = TopicSpec(
    "/effort_commands", "sensor_msgs/msg/JointState", QOS_STREAM,
    "named effort commands (N*m); header.stamp = stamp of the joint state they answer")
CONTROLLER_INTERNALS = TopicSpec(
    "/controller/internals", "sensor_msgs/msg/JointState", QOS_STREAM,
    "law internals packed as names '<signal>/<joint>' in `position`; same stamp as the state")
FAULTS = TopicSpec(
    "/scenario/faults", "rcl_interfaces/msg/ParameterEvent", QOS_FAULTS,
    "fault inputs named as /scenario's fault parameters (direction.<joint>, friction.<joint>."
    "<field>, wrench.<arm>.force_n|torque_nm, mass_scale.<arm>); stamp = onset (sim time); "
    "a complete state in new_parameters (with schedule.phase|index|count), a partial one in "
    "changed_parameters (dualarm_sim.faults)")
SCHEDULE = TopicSpec(
    "/scenario/schedule", "rcl_interfaces/msg/ParameterEvent", QOS_SCHEDULE,
    "the whole fault schedule in one latched message: message i of /scenario/faults as "
    "new_parameters named '<i>.<name>', its onset (ns) as '<i>.onset_ns' "
    "(dualarm_sim.faults.schedule_message); a late joiner gets all of it")
GROUND_TRUTH = TopicSpec(
    "/simulator/ground_truth", "sensor_msgs/msg/JointState", QOS_STREAM,
    "simulator truth for analysis only (true acceleration, direction gains); "
    "no controller subscribes to it")

CONTROLLER_INFO = TopicSpec(
    "/controller/info", "std_msgs/msg/String", QOS_FAULTS,
    'latched JSON {"law", "gain_set", "rate_hz", "joints", "n_arms", "arms", "signals"} '
    "(dualarm_controller.info.controller_info)")
STUDY_EVENTS = TopicSpec(
    "/study/events", "std_msgs/msg/String", QOS_FAULTS,
    'JSON events, e.g. {"event": "diverged", "t_s": 20.42, "reason": "..."} or '
    '{"event": "controller_failure", ...}; from the simulator "stopped" (reached '
    'stop_after_s), "plant_fault", "joint_limit" (joint, kind, hits), "faults_dropped" '
    '(count, total, reason: valid fault messages not kept), "graph_conflict" and '
    '"graph_conflict_cleared"')


def study_event_json(event: str, t_s: float, **fields: object) -> str:
    """A `/study/events` JSON object: {"event": ..., "t_s": ..., ...}."""
    return json.dumps({"event": event, "t_s": float(t_s), **fields}, allow_nan=False,
                      separators=(",", ":"))


def ros2_control_topic(arm: str) -> TopicSpec:
    """`/<arm>_effort_controller/commands`: Float64MultiArray in the `joints` order."""
    return TopicSpec(f"/{arm}_effort_controller/commands", "std_msgs/msg/Float64MultiArray",
                     QOS_ROS2_CONTROL, f"ros2_control effort commands for {arm}")


def message_class(ros_type: str) -> type:
    """The rosidl Python class of ``pkg/msg/Type``, e.g. ``sensor_msgs.msg.JointState``.

    Raises:
        ValueError: the name is not ``pkg/msg/Type`` or no such message is installed.
    """
    pkg, sep, rest = ros_type.partition("/msg/")
    if not sep or not pkg or not rest or "/" in rest:
        raise ValueError(f"not a ROS message type name (pkg/msg/Type): {ros_type!r}")
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), rest)
    except (ImportError, AttributeError):
        raise ValueError(f"message type {ros_type} is not installed") from None


def with_history(qos: QoSProfile, history: HistoryPolicy) -> QoSProfile:
    """A copy of ``qos`` with another history policy (rclpy profiles are mutable)."""
    return QoSProfile(history=history, depth=qos.depth, reliability=qos.reliability,
                      durability=qos.durability)


GRAPH_TOPICS = (CLOCK, JOINT_STATES, EFFORT_COMMANDS, CONTROLLER_INTERNALS, FAULTS, SCHEDULE,
                GROUND_TRUTH, CONTROLLER_INFO, STUDY_EVENTS)


def topic_spec(name: str, arms: Sequence[str] = ()) -> TopicSpec:
    """The contract's spec for a topic name (ValueError naming it when unknown)."""
    known = {s.name: s for s in GRAPH_TOPICS}
    known.update({s.name: s for s in (ros2_control_topic(a) for a in arms)})
    if name in known:
        return known[name]
    prefix, suffix = "/", "_effort_controller/commands"
    if name.startswith(prefix) and name.endswith(suffix) and len(name) > len(prefix + suffix):
        return ros2_control_topic(name[len(prefix):-len(suffix)])
    raise ConfigError("", name, f"unknown topic (known: {', '.join(sorted(known))}, "
                     "/<arm>_effort_controller/commands)")


SIGNAL_SEPARATOR = "/"


def pack_signals(signals: dict[str, np.ndarray], joint_names: list[str]) -> tuple[list[str],
                                                                                 list[float]]:
    """Names '<signal>/<joint>' and their values, signal by signal in joint order."""
    names, values = pack_signal_array(signals, joint_names)
    return list(names), values.tolist()


def pack_signal_array(signals: dict[str, np.ndarray],
                      joint_names: Sequence[str]) -> tuple[tuple[str, ...], np.ndarray]:
    """``pack_signals`` as (cached names tuple, float64 array): no list round trip."""
    names = _packed_names(tuple(signals), tuple(joint_names))
    return names, np.concatenate([np.asarray(v, dtype=float).reshape(-1)
                                  for v in signals.values()])


@functools.lru_cache(maxsize=64)
def _packed_names(signals: tuple[str, ...], joint_names: tuple[str, ...]) -> tuple[str, ...]:
    return tuple(f"{s}{SIGNAL_SEPARATOR}{j}" for s in signals for j in joint_names)


def unpack_signals(names: Sequence[str], values: Sequence[float] | np.ndarray,
                   joint_names: list[str]) -> dict[str, np.ndarray]:
    """Inverse of pack_signals, by name: each signal comes back in `joint_names` order."""
    layout = _layout(tuple(names), tuple(joint_names))
    vals = np.asarray(values, dtype=float)
    out = {}
    for signal, (positions, targets) in layout.items():
        vec = np.full(len(joint_names), np.nan)
        vec[targets] = vals[positions]
        out[signal] = vec
    return out


@functools.lru_cache(maxsize=64)
def _layout(names: tuple[str, ...], joint_names: tuple[str, ...]) -> dict[str, tuple]:
    """Where each signal's values sit in a packed message (messages repeat one layout)."""
    index = {j: i for i, j in enumerate(joint_names)}
    found: dict[str, tuple[list[int], list[int]]] = {}
    for pos, name in enumerate(names):
        signal, _, joint = name.partition(SIGNAL_SEPARATOR)
        if joint in index and signal:
            entry = found.setdefault(signal, ([], []))
            entry[0].append(pos)
            entry[1].append(index[joint])
    return {k: (np.array(p), np.array(t)) for k, (p, t) in found.items()}
