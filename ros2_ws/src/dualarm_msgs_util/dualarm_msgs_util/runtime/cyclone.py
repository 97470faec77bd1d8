"""The Cyclone DDS backend: rclpy-shaped nodes on cyclonedds-python 11.0.1, ROS 2 wire format.

Wire conventions follow rmw_cyclonedds_cpp (Jazzy): DDS topic ``rt/<fqn>``, type
``pkg::msg::dds_::Type_`` (keyless, @final, XCDR1), ``typehash=RIHS01_...;`` in the
USER_DATA of every reader and writer, reliable max_blocking_time infinite,
writer autodispose off, durability service for transient-local writers.

Threading: no DDS listeners at all (writing from a listener thread to a reader in
the same process deadlocked). Callbacks run on the thread that spins an
``Executor``: it blocks on a WaitSet (one ReadCondition per subscription plus a
GuardCondition for wake-ups) and then takes raw CDR bytes with ``ddspy_take``.
Samples are written as ready CDR bytes with ``ddspy_write`` (fast codec for hot
types, cyclonedds' own serialiser otherwise).

Discovery is localhost-only unless ``DUALARM_DISCOVERY`` says otherwise (see
``discovery_config``). Nodes are announced on ``ros_discovery_info`` (so that
``ros2 node list`` sees them) by ``discovery_info.Announcer``, installed as the graph
hook at import (see ``set_graph_hook``).
"""

from __future__ import annotations

import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

from cyclonedds._clayer import ddspy_take, ddspy_write
from cyclonedds.core import (
    DDSException,
    Entity,
    GuardCondition,
    InstanceState,
    Policy,
    Qos,
    ReadCondition,
    SampleState,
    ViewState,
    WaitSet,
)
from cyclonedds.domain import Domain, DomainParticipant
from cyclonedds.pub import DataWriter
from cyclonedds.sub import DataReader
from cyclonedds.topic import Topic

from . import cdr, discovery_info, names, typesys
from .params import (
    Override,
    Parameter,
    ParameterError,
    ParameterType,
    RosArgs,
    check_override,
    parse_ros_args,
)
from .qos import (
    QOS_CLOCK,
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    as_profile,
)

DDS_INFINITY = 0x7FFFFFFFFFFFFFFF
_ANY_STATE = SampleState.Any | ViewState.Any | InstanceState.Any
_TAKE_BATCH = 64
MAX_PARTICIPANTS = 32

# ------------------------------------------------------------------ configuration


def discovery_config(mode: str | None = None) -> str | None:
    """Cyclone XML for the discovery scope; None means "Cyclone's own defaults".

    ``DUALARM_DISCOVERY`` (or ``mode``): ``localhost`` (default) - loopback only,
    no multicast, unicast peer 127.0.0.1, participant indices 0..31 so ~8+
    processes per domain find each other (like ROS_AUTOMATIC_DISCOVERY_RANGE=
    LOCALHOST); ``subnet`` - Cyclone defaults (multicast on the default
    interface), an explicit opt-in; ``uri`` - use the user's CYCLONEDDS_URI as is.
    """
    mode = (mode or os.environ.get("DUALARM_DISCOVERY") or "localhost").lower()
    if mode == "localhost":
        return (
            '<CycloneDDS><Domain Id="any"><General>'
            '<Interfaces><NetworkInterface address="127.0.0.1"/></Interfaces>'
            "<AllowMulticast>false</AllowMulticast></General>"
            "<Discovery><ParticipantIndex>auto</ParticipantIndex>"
            f"<MaxAutoParticipantIndex>{MAX_PARTICIPANTS - 1}</MaxAutoParticipantIndex>"
            '<Peers><Peer address="127.0.0.1"/></Peers></Discovery>'
            "</Domain></CycloneDDS>"
        )
    if mode == "subnet":
        return '<CycloneDDS><Domain Id="any"/></CycloneDDS>'
    if mode == "uri":
        return None
    raise ValueError(f"DUALARM_DISCOVERY must be localhost, subnet or uri, not {mode!r}")


def _dds_delete(entity: Entity | None) -> None:
    """Delete a DDS entity now (and stop cyclonedds-python deleting it again later)."""
    if entity is None:
        return
    ref = getattr(entity, "_ref", None)
    if ref is not None and ref in Entity._entities:
        del Entity._entities[ref]
        entity._delete(ref)


def _dds_qos(profile: QoSProfile, ros_type: str, writer: bool) -> Qos:
    """Map a QoSProfile to Cyclone policies the way rmw_cyclonedds_cpp does."""
    if profile.history is HistoryPolicy.KEEP_ALL:
        history: Any = Policy.History.KeepAll
    else:
        history = Policy.History.KeepLast(profile.depth)
    pols: list[Any] = [
        history,
        Policy.Reliability.Reliable(DDS_INFINITY)
        if profile.reliability is ReliabilityPolicy.RELIABLE
        else Policy.Reliability.BestEffort,
        Policy.Durability.TransientLocal
        if profile.durability is DurabilityPolicy.TRANSIENT_LOCAL
        else Policy.Durability.Volatile,
        Policy.Userdata(f"typehash={typesys.type_hash(ros_type)};".encode()),
        Policy.DataRepresentation(use_cdrv0_representation=True),
    ]
    if writer:
        pols.append(Policy.WriterDataLifecycle(autodispose=False))
        if profile.durability is DurabilityPolicy.TRANSIENT_LOCAL:
            pols.append(Policy.DurabilityService(0, history, -1, -1, -1))
    return Qos(*pols)


# ------------------------------------------------------------------ time, clock, logging


@dataclass(frozen=True, order=True)
class Time:
    """A point in time in nanoseconds (the part of ``rclpy.time.Time`` nodes use)."""

    nanoseconds: int = 0

    def seconds_nanoseconds(self) -> tuple[int, int]:
        """(sec, nanosec) as in builtin_interfaces/Time."""
        return divmod(self.nanoseconds, 1_000_000_000)

    def to_msg(self) -> Any:
        """builtin_interfaces/msg/Time of this backend."""
        sec, nsec = self.seconds_nanoseconds()
        return typesys.message_class("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)

    @classmethod
    def from_msg(cls, msg: Any) -> Time:
        """From a builtin_interfaces/Time (or anything with sec/nanosec)."""
        return cls(msg.sec * 1_000_000_000 + msg.nanosec)


class Clock:
    """A node's ROS clock: system time, or the last /clock sample when use_sim_time."""

    def __init__(self) -> None:
        self._sim = False
        self._sim_ns = 0
        self._lock = threading.Lock()

    @property
    def ros_time_is_active(self) -> bool:
        """True when time comes from /clock."""
        return self._sim

    def now(self) -> Time:
        """Current time (0 on sim time before the first /clock, like rclpy)."""
        return Time(self._sim_ns if self._sim else time.time_ns())

    def _set_sim(self, ns: int) -> None:
        with self._lock:
            self._sim_ns = ns


_LEVELS = {"debug": 10, "info": 20, "warn": 30, "warning": 30, "error": 40, "fatal": 50}


class Logger:
    """rclpy-style logger (debug/info/warning/error/fatal, once/throttle/skip_first)."""

    def __init__(self, name: str, clock: Clock, level: str | None = None) -> None:
        self.name = name
        self._clock = clock
        self._py = logging.getLogger(f"dualarm.{name}")
        if not logging.getLogger("dualarm").handlers:
            handler = logging.StreamHandler(sys.stderr)
            handler.setFormatter(logging.Formatter("%(message)s"))
            root = logging.getLogger("dualarm")
            root.addHandler(handler)
            root.setLevel(logging.INFO)
            root.propagate = False
        if level:
            self._py.setLevel(_LEVELS.get(level, 20))
        self._seen: dict[tuple[str, str], float] = {}

    def set_level(self, level: str) -> None:
        """Set the severity threshold ('debug', 'info', ...)."""
        self._py.setLevel(_LEVELS[level.lower()])

    def _log(self, sev: str, msg: str, once: bool = False, throttle_duration_sec: float = 0.0,
             skip_first: bool = False) -> bool:
        level = _LEVELS[sev]
        if not self._py.isEnabledFor(level):
            return False
        if once or throttle_duration_sec or skip_first:
            key = (sev, str(msg))
            now = time.monotonic()
            last = self._seen.get(key)
            if last is None:
                self._seen[key] = now
                if skip_first:
                    return False
            elif once or (throttle_duration_sec and now - last < throttle_duration_sec):
                return False
            else:
                self._seen[key] = now
        stamp = self._clock.now().nanoseconds / 1e9
        self._py.log(level, "[%s] [%.9f] [%s]: %s", sev.upper().replace("WARNING", "WARN"),
                     stamp, self.name, msg)
        return True

    def debug(self, msg: str, **kw: Any) -> bool:
        """Log at DEBUG."""
        return self._log("debug", msg, **kw)

    def info(self, msg: str, **kw: Any) -> bool:
        """Log at INFO."""
        return self._log("info", msg, **kw)

    def warning(self, msg: str, **kw: Any) -> bool:
        """Log at WARN."""
        return self._log("warning", msg, **kw)

    warn = warning

    def error(self, msg: str, **kw: Any) -> bool:
        """Log at ERROR."""
        return self._log("error", msg, **kw)

    def fatal(self, msg: str, **kw: Any) -> bool:
        """Log at FATAL."""
        return self._log("fatal", msg, **kw)


# ------------------------------------------------------------------ context


@dataclass
class GraphNode:
    """What ros_discovery_info announces per node (for the future announcer)."""

    namespace: str
    name: str
    reader_gids: list[bytes]
    writer_gids: list[bytes]


@dataclass
class GraphSnapshot:
    """The process's graph: participant GUID and its nodes' endpoints."""

    participant_gid: bytes
    nodes: list[GraphNode] = field(default_factory=list)


GraphHook = Callable[["_Context", GraphSnapshot], None]
_GRAPH_HOOK: GraphHook | None = None


def set_graph_hook(hook: GraphHook | None) -> None:
    """Register the callable told about every graph change (node/endpoint added/removed).

    This is where the ros_discovery_info announcer (ParticipantEntitiesInfo on a
    reliable transient-local keep-last-1 writer) plugs in; it is called on the
    thread making the change, never from a DDS listener.
    """
    global _GRAPH_HOOK
    _GRAPH_HOOK = hook


class _Context:
    """One DDS participant per process/context, shared by all nodes (as rmw does)."""

    def __init__(self, args: Sequence[str] | None, domain_id: int | None) -> None:
        if domain_id is None:
            env = os.environ.get("ROS_DOMAIN_ID", "").strip()
            domain_id = int(env) if env else 0
        if not 0 <= domain_id <= 232:
            raise ValueError(f"domain id must be in 0..232, got {domain_id}")
        self.args: RosArgs = parse_ros_args(args if args is not None else sys.argv)
        self.domain_id = domain_id
        config = discovery_config()
        self.domain = Domain(domain_id, config) if config is not None else None
        # USER_DATA "enclave=/;" as rmw_cyclonedds_cpp sets it (ROS 2 graph cache reads it)
        self.participant = DomainParticipant(domain_id, qos=discovery_info.participant_qos())
        self.topics: dict[str, tuple[Topic, str]] = {}
        self.nodes: list[Node] = []
        self.lock = threading.RLock()
        self.version = 0
        self.guards: list[GuardCondition] = []
        self.shutdown_event = threading.Event()

    def topic(self, dds_name: str, ros_type: str) -> Topic:
        """The (cached) DDS topic; one type per name, as DDS requires."""
        with self.lock:
            hit = self.topics.get(dds_name)
            if hit is not None:
                if hit[1] != ros_type:
                    raise TypeError(f"topic '{dds_name[2:]}' already has type {hit[1]}, "
                                    f"not {ros_type}")
                return hit[0]
            topic = Topic(self.participant, dds_name, typesys.message_class(ros_type))
            self.topics[dds_name] = (topic, ros_type)
            return topic

    def changed(self) -> None:
        """Note a graph change: wake executors and tell the graph hook."""
        with self.lock:
            self.version += 1
            guards = list(self.guards)
        for g in guards:
            g.set(True)
        if _GRAPH_HOOK is not None:
            _GRAPH_HOOK(self, self.snapshot())

    def snapshot(self) -> GraphSnapshot:
        """Current nodes and endpoint GUIDs."""
        snap = GraphSnapshot(self.participant.guid.bytes)
        for node in list(self.nodes):
            snap.nodes.append(GraphNode(
                node.get_namespace(), node.get_name(),
                [s._reader.guid.bytes for s in node._subs if not s._internal],
                [p._writer.guid.bytes for p in node._pubs]))
        return snap

    def close(self) -> None:
        self.shutdown_event.set()
        for g in list(self.guards):
            g.set(True)
        for node in list(self.nodes):
            node.destroy_node()
        if _GRAPH_HOOK is not None:  # last word (no nodes): the announcer frees its writer
            _GRAPH_HOOK(self, self.snapshot())
        for topic, _ in self.topics.values():
            _dds_delete(topic)
        self.topics.clear()
        for g in list(self.guards):
            _dds_delete(g)
        self.guards.clear()
        _dds_delete(self.participant)
        _dds_delete(self.domain)


_CTX: _Context | None = None
_CTX_LOCK = threading.Lock()


def init(args: Sequence[str] | None = None, domain_id: int | None = None) -> None:
    """Create the process context (participant). ``args`` default to sys.argv."""
    global _CTX
    with _CTX_LOCK:
        if _CTX is not None:
            raise RuntimeError("runtime.init() called twice without shutdown()")
        _CTX = _Context(args, domain_id)


def ok() -> bool:
    """True between init() and shutdown()."""
    return _CTX is not None and not _CTX.shutdown_event.is_set()


def shutdown() -> None:
    """Destroy every node and the participant."""
    global _CTX
    with _CTX_LOCK:
        ctx, _CTX = _CTX, None
    if ctx is not None:
        ctx.close()


def context() -> _Context:
    """The active context (raises if init() was not called)."""
    if _CTX is None:
        raise RuntimeError("call runtime.init() first")
    return _CTX


def message_type(name: str) -> type:
    """The generated class for a ROS message type name."""
    return typesys.message_class(name)


# ------------------------------------------------------------------ entities


class Publisher:
    """A DDS writer on ``rt/<topic>``; ``publish`` takes a message or ready CDR bytes."""

    def __init__(self, node: Node, msg_type: type, topic: str, qos: QoSProfile) -> None:
        self.msg_type = msg_type
        self.ros_type = typesys.ros_typename(msg_type)
        self.topic_name = topic
        self.qos_profile = qos
        ctx = node._ctx
        self._writer = DataWriter(ctx.participant, ctx.topic(names.dds_topic(topic), self.ros_type),
                                  _dds_qos(qos, self.ros_type, writer=True))
        self._ref = self._writer._ref
        self._encode = cdr.encoder_for(self.ros_type)

    def publish(self, msg: Any) -> None:
        """Write one sample: a message of ``msg_type`` or its serialised CDR bytes."""
        if isinstance(msg, (bytes, bytearray, memoryview)):
            data = bytes(msg)
        elif isinstance(msg, self.msg_type):
            data = self._encode(msg) if self._encode else msg.serialize(use_version_2=False)
        else:
            raise TypeError(f"publisher on '{self.topic_name}' takes {self.ros_type}, "
                            f"not {type(msg).__name__}")
        self.publish_raw(data)

    def publish_raw(self, data: bytes) -> None:
        """Write ready CDR bytes (encapsulation header included) without re-serialising."""
        if len(data) & 3:
            data = data + b"\0" * (-len(data) & 3)
        ret = ddspy_write(self._ref, data)
        if ret < 0:
            raise DDSException(ret, f"writing on '{self.topic_name}'")

    def get_subscription_count(self) -> int:
        """Number of matched readers (local and remote)."""
        return len(self._writer.get_matched_subscriptions())

    def destroy(self) -> None:
        """Delete the writer."""
        _dds_delete(self._writer)


class Subscription:
    """A DDS reader on ``rt/<topic>``; callbacks run on the spinning executor's thread."""

    def __init__(self, node: Node, msg_type: type, topic: str, callback: Callable[[Any], None],
                 qos: QoSProfile, raw: bool = False, internal: bool = False) -> None:
        self.msg_type = msg_type
        self.ros_type = typesys.ros_typename(msg_type)
        self.topic_name = topic
        self.qos_profile = qos
        self.callback = callback
        self.raw = raw
        self._internal = internal
        ctx = node._ctx
        self._reader = DataReader(ctx.participant, ctx.topic(names.dds_topic(topic), self.ros_type),
                                  _dds_qos(qos, self.ros_type, writer=False))
        self._ref = self._reader._ref
        self._cond = ReadCondition(self._reader, _ANY_STATE)
        self._decode = cdr.decoder_for(self.ros_type)
        self._destroyed = False

    def take_raw(self) -> list[bytes]:
        """All samples waiting, as the CDR bytes received (header and padding included)."""
        if self._destroyed:
            return []
        out: list[bytes] = []
        while True:
            got = ddspy_take(self._ref, _ANY_STATE, _TAKE_BATCH)
            if isinstance(got, int):
                if self._destroyed:
                    return out
                raise DDSException(got, f"taking from '{self.topic_name}'")
            out.extend(data for data, info in got if info.valid_data)
            if len(got) < _TAKE_BATCH:
                return out

    def deserialize(self, data: bytes) -> Any:
        """CDR bytes -> message (fast codec when there is one)."""
        if self._decode is not None:
            return self._decode(data, self.msg_type)
        return self.msg_type.deserialize(data)

    def _dispatch(self) -> int:
        samples = self.take_raw()
        for data in samples:
            if self._destroyed:
                break
            self.callback(data if self.raw else self.deserialize(data))
        return len(samples)

    def get_publisher_count(self) -> int:
        """Number of matched writers (local and remote)."""
        return len(self._reader.get_matched_publications())

    def destroy(self) -> None:
        """Delete the reader (and its read condition)."""
        self._destroyed = True
        _dds_delete(self._cond)
        _dds_delete(self._reader)


class Timer:
    """Periodic callback on the node's clock (wall, or sim time from /clock)."""

    def __init__(self, node: Node, period_s: float, callback: Callable[[], None],
                 autostart: bool = True) -> None:
        if not period_s > 0 or not math.isfinite(period_s):
            raise ValueError(f"timer period must be > 0 s, got {period_s}")
        self.timer_period_ns = int(round(period_s * 1e9))
        self.callback = callback
        self._node = node
        self._sim = node._clock.ros_time_is_active
        self._canceled = not autostart
        self._next = 0
        self.reset() if autostart else None

    def _now(self) -> int:
        return self._node._clock.now().nanoseconds if self._sim else time.monotonic_ns()

    def reset(self) -> None:
        """(Re)start counting a period from now."""
        self._canceled = False
        self._next = self._now() + self.timer_period_ns

    def cancel(self) -> None:
        """Stop firing until reset()."""
        self._canceled = True

    def is_canceled(self) -> bool:
        """True after cancel()."""
        return self._canceled

    def time_until_next_call(self) -> int | None:
        """Nanoseconds until due (None when canceled)."""
        return None if self._canceled else self._next - self._now()

    def _due(self) -> bool:
        if self._canceled:
            return False
        now = self._now()
        if self._sim and now < self._next - self.timer_period_ns:  # sim time went back
            self._next = now + self.timer_period_ns
        return now >= self._next

    def _fire(self) -> None:
        # rcl_timer_call: advance by exactly one period, skip missed periods.
        now = self._now()
        self._next += self.timer_period_ns
        if self._next < now:
            ahead = now - self._next
            self._next += (1 + (ahead - 1) // self.timer_period_ns) * self.timer_period_ns
        self.callback()

    def destroy(self) -> None:
        """Remove the timer from its node."""
        self._canceled = True
        if self in self._node._timers:
            self._node._timers.remove(self)


class Node:
    """rclpy-shaped node on the shared participant."""

    def __init__(self, node_name: str, *, namespace: str = "",
                 parameter_overrides: Any = None, cli_args: Sequence[str] | None = None) -> None:
        self._ctx = context()
        args = self._ctx.args
        if cli_args is not None:
            args = args.merged_with(parse_ros_args(list(cli_args)))
        self._args = args
        name = args.node_name.get(node_name, args.node_name.get(None, node_name))
        ns = args.namespace.get(node_name, args.namespace.get(None, namespace))
        self._name = names.validate_node_name(name)
        self._ns = names.normalize_namespace(ns)
        self._fqn = self._ns.rstrip("/") + "/" + self._name
        self._overrides: dict[str, Override] = args.overrides_for(self._fqn)
        for pname, value in _overrides_items(parameter_overrides):
            self._overrides[pname] = Override(value, "parameter_overrides")
        self._params: dict[str, Parameter] = {}
        self._pubs: list[Publisher] = []
        self._subs: list[Subscription] = []
        self._timers: list[Timer] = []
        self._clock = Clock()
        self._logger = Logger(self._fqn.lstrip("/").replace("/", "."), self._clock,
                              args.log_level)
        self._destroyed = False
        use_sim = self.declare_parameter("use_sim_time", False).value
        if use_sim:
            self._clock._sim = True
            clock_cls = typesys.message_class("rosgraph_msgs/msg/Clock")
            self._subs.append(Subscription(self, clock_cls, "/clock", self._on_clock, QOS_CLOCK,
                                           raw=True, internal=True))
        with self._ctx.lock:
            self._ctx.nodes.append(self)
        self._ctx.changed()

    def _on_clock(self, data: bytes) -> None:
        """Raw: a /clock sample arrives every lockstep step, 8 bytes need no message."""
        self._clock._set_sim(cdr.decode_clock_ns(data))

    # names, clock, logger
    def get_name(self) -> str:
        """Node name (after ``__node`` remapping)."""
        return self._name

    def get_namespace(self) -> str:
        """Node namespace, '/' when none."""
        return self._ns

    def get_fully_qualified_name(self) -> str:
        """``/ns/name``."""
        return self._fqn

    def get_clock(self) -> Clock:
        """The node's ROS clock (sim time when use_sim_time)."""
        return self._clock

    def get_logger(self) -> Logger:
        """The node's logger."""
        return self._logger

    def resolve_topic_name(self, topic: str) -> str:
        """Fully qualified, remapped topic name."""
        fqn = names.resolve(topic, self._name, self._ns)
        return names.apply_remaps(fqn, self._args.remaps, self._name, self._ns)

    # endpoints
    def create_publisher(self, msg_type: type, topic: str, qos_profile: QoSProfile | int,
                         **_: Any) -> Publisher:
        """Writer on ``topic`` (rclpy signature; extra rclpy kwargs are ignored)."""
        pub = Publisher(self, msg_type, self.resolve_topic_name(topic), as_profile(qos_profile))
        self._pubs.append(pub)
        self._ctx.changed()
        return pub

    def create_subscription(self, msg_type: type, topic: str, callback: Callable[[Any], None],
                            qos_profile: QoSProfile | int, *, raw: bool = False,
                            **_: Any) -> Subscription:
        """Reader on ``topic``; ``raw=True`` hands the callback the CDR bytes as received."""
        sub = Subscription(self, msg_type, self.resolve_topic_name(topic), callback,
                           as_profile(qos_profile), raw=raw)
        self._subs.append(sub)
        self._ctx.changed()
        return sub

    def create_timer(self, timer_period_sec: float, callback: Callable[[], None],
                     callback_group: Any = None, clock: Any = None,
                     autostart: bool = True) -> Timer:
        """Periodic callback on the node clock (sim time when use_sim_time is true)."""
        timer = Timer(self, timer_period_sec, callback, autostart)
        self._timers.append(timer)
        self._ctx.changed()
        return timer

    def destroy_publisher(self, pub: Publisher) -> None:
        """Delete one publisher."""
        if pub in self._pubs:
            self._pubs.remove(pub)
            pub.destroy()
            self._ctx.changed()

    def destroy_subscription(self, sub: Subscription) -> None:
        """Delete one subscription."""
        if sub in self._subs:
            self._subs.remove(sub)
            sub.destroy()
            self._ctx.changed()

    def destroy_timer(self, timer: Timer) -> None:
        """Delete one timer."""
        timer.destroy()

    def count_publishers(self, topic: str) -> int:
        """Writers matched by this node's readers on ``topic`` (no built-in topics are read)."""
        fqn = self.resolve_topic_name(topic)
        return max((s.get_publisher_count() for s in self._subs if s.topic_name == fqn),
                   default=0)

    def count_subscribers(self, topic: str) -> int:
        """Readers matched by this node's writers on ``topic`` (no built-in topics are read)."""
        fqn = self.resolve_topic_name(topic)
        return max((p.get_subscription_count() for p in self._pubs if p.topic_name == fqn),
                   default=0)

    # parameters
    def declare_parameter(self, name: str, value: Any = None, descriptor: Any = None,
                          ignore_override: bool = False) -> Parameter:
        """Declare a statically typed parameter; a CLI/file override must have its type.

        ``value`` may be a ParameterType to declare a type without a default (needed for
        list parameters whose natural default is empty).
        """
        if name in self._params:
            raise ParameterError(f"parameter '{name}' of node '{self._fqn}' already declared")
        if isinstance(value, ParameterType):
            declared, value = value, None
        else:
            if isinstance(value, tuple):
                value = list(value)
            try:
                declared = ParameterType.of(value)
            except TypeError as exc:
                raise ParameterError(f"parameter '{name}' of node '{self._fqn}': {exc}") from exc
        ov = None if ignore_override else self._overrides.get(name)
        if ov is not None:
            value = check_override(declared, name, self._fqn, ov)
        param = Parameter(name, value, declared if value is not None or declared else
                          ParameterType.NOT_SET)
        self._params[name] = param
        return param

    def declare_parameters(self, namespace: str,
                           parameters: Iterable[tuple[str, Any] | tuple[str]]) -> list[Parameter]:
        """Declare several ``(name, default)`` pairs under ``namespace`` (rclpy signature)."""
        out = []
        for entry in parameters:
            pname = f"{namespace}.{entry[0]}" if namespace else entry[0]
            out.append(self.declare_parameter(pname, entry[1] if len(entry) > 1 else None))
        return out

    def has_parameter(self, name: str) -> bool:
        """True if declared."""
        return name in self._params

    def get_parameter(self, name: str) -> Parameter:
        """A declared parameter (ParameterError if undeclared or declared without value)."""
        param = self._params.get(name)
        if param is None:
            raise ParameterError(f"parameter '{name}' of node '{self._fqn}' is not declared")
        if param.value is None and param.type_ is not ParameterType.NOT_SET:
            raise ParameterError(
                f"parameter '{name}' of node '{self._fqn}' is declared {param.type_.name} "
                "without a default and no value was given")
        return param

    def get_parameters(self, names_: Iterable[str]) -> list[Parameter]:
        """Several declared parameters."""
        return [self.get_parameter(n) for n in names_]

    def get_parameters_by_prefix(self, prefix: str) -> dict[str, Parameter]:
        """Declared parameters under ``prefix.`` keyed by the rest of their name."""
        pre = prefix + "." if prefix else ""
        return {n[len(pre):]: p for n, p in self._params.items() if n.startswith(pre)}

    def undeclared_overrides(self) -> list[str]:
        """Overrides given for this node that it never declared (likely typos)."""
        return sorted(n for n in self._overrides if n not in self._params)

    def destroy_node(self) -> None:
        """Delete all the node's endpoints and timers."""
        if self._destroyed:
            return
        self._destroyed = True
        for sub in self._subs:
            sub.destroy()
        for pub in self._pubs:
            pub.destroy()
        self._subs.clear()
        self._pubs.clear()
        self._timers.clear()
        with self._ctx.lock:
            if self in self._ctx.nodes:
                self._ctx.nodes.remove(self)
        self._ctx.changed()


def _overrides_items(overrides: Any) -> list[tuple[str, Any]]:
    if not overrides:
        return []
    if isinstance(overrides, dict):
        return list(overrides.items())
    out = []
    for item in overrides:
        if isinstance(item, Parameter) or hasattr(item, "name"):
            out.append((item.name, item.value))
        else:
            out.append((item[0], item[1]))
    return out


def create_node(name: str, namespace: str = "", parameter_overrides: Any = None,
                args: Sequence[str] | None = None) -> Node:
    """A new node in the active context."""
    return Node(name, namespace=namespace, parameter_overrides=parameter_overrides,
                cli_args=args)


# ------------------------------------------------------------------ executor


class Executor:
    """Single-threaded executor over several nodes: WaitSet -> take -> callbacks -> timers."""

    def __init__(self) -> None:
        self._ctx = context()
        self._nodes: list[Node] = []
        self._ws = WaitSet(self._ctx.participant)
        self._guard = GuardCondition(self._ctx.participant)
        self._ws.attach(self._guard)
        with self._ctx.lock:
            self._ctx.guards.append(self._guard)
        self._attached: dict[int, Any] = {}
        self._version = -1
        self._members = 0  # bumped by add_node/remove_node
        self._synced: tuple[int, int] | None = None
        self._sub_cache: list[Subscription] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def add_node(self, node: Node) -> bool:
        """Spin ``node`` too."""
        with self._lock:
            if node in self._nodes:
                return False
            self._nodes.append(node)
            self._members += 1
        self._guard.set(True)
        return True

    def remove_node(self, node: Node) -> None:
        """Stop spinning ``node``."""
        with self._lock:
            if node in self._nodes:
                self._nodes.remove(node)
                self._members += 1
        self._guard.set(True)

    def get_nodes(self) -> list[Node]:
        """Nodes being spun."""
        with self._lock:
            return list(self._nodes)

    def _subs(self) -> list[Subscription]:
        return [s for n in self.get_nodes() if not n._destroyed for s in list(n._subs)]

    def _sync(self, subs: list[Subscription]) -> None:
        want = {id(s._cond): s._cond for s in subs if not s._destroyed}
        for key in list(self._attached):
            if key not in want:
                cond = self._attached.pop(key)
                try:
                    self._ws.detach(cond)
                except DDSException:  # already deleted with its reader
                    self._ws.attached = [a for a in self._ws.attached if a[0] is not cond]
        for key, cond in want.items():
            if key not in self._attached:
                self._ws.attach(cond)
                self._attached[key] = cond

    def spin_once(self, timeout_sec: float | None = None) -> int:
        """Wait up to ``timeout_sec`` (None: forever) for work, then run all that is ready.

        Returns the number of callbacks run.
        """
        if not ok():
            return 0
        # Subscriptions change only with the graph (ctx.version) or the node set: do not
        # rebuild the list and the WaitSet attachments on every wake-up of the hot loop.
        key = (self._ctx.version, self._members)
        if key != self._synced:
            self._sub_cache = self._subs()
            self._sync(self._sub_cache)
            self._synced = key
        subs = self._sub_cache
        timers = [t for n in self.get_nodes() for t in list(n._timers)]
        ran = self._run_timers(timers)
        if ran:
            return ran
        wait_ns = DDS_INFINITY if timeout_sec is None else max(0, int(timeout_sec * 1e9))
        for t in timers:
            if not t._sim and not t._canceled:
                wait_ns = min(wait_ns, max(0, t._next - time.monotonic_ns()))
        self._ws.wait(wait_ns)
        self._guard.take()  # atomic read-and-reset: no lost wake-ups
        for sub in subs:
            if not sub._destroyed:
                ran += sub._dispatch()
        return ran + self._run_timers(timers)

    @staticmethod
    def _run_timers(timers: list[Timer]) -> int:
        ran = 0
        for t in timers:
            if t._due():
                t._fire()
                ran += 1
        return ran

    def spin_until(self, predicate: Callable[[], bool], timeout_sec: float | None = None) -> bool:
        """Spin until ``predicate()`` is true (True) or the timeout passes (False)."""
        deadline = None if timeout_sec is None else time.monotonic() + timeout_sec
        while ok() and not predicate():
            if deadline is None:
                self.spin_once(0.1)
                continue
            left = deadline - time.monotonic()
            if left <= 0:
                return predicate()
            self.spin_once(min(left, 0.1))
        return predicate()

    def spin(self) -> None:
        """Spin until shutdown() (of the executor or the context)."""
        while ok() and not self._stop.is_set():
            self.spin_once(0.5)

    def spin_in_background(self) -> threading.Thread:
        """Spin on a daemon thread (tests); stop with shutdown()."""
        if self._thread is not None:
            return self._thread
        self._stop.clear()
        self._thread = threading.Thread(target=self.spin, name="dualarm-executor", daemon=True)
        self._thread.start()
        return self._thread

    def wake(self) -> None:
        """Make a blocked spin_once return early."""
        self._guard.set(True)

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Stop a background spin and release the WaitSet."""
        self._stop.set()
        self._guard.set(True)
        if self._thread is not None:
            self._thread.join(timeout_sec)
            if self._thread.is_alive():
                return False
            self._thread = None
        ctx = _CTX
        if ctx is not None:
            with ctx.lock:
                if self._guard in ctx.guards:
                    ctx.guards.remove(self._guard)
        self._attached.clear()
        self._ws.attached = []
        _dds_delete(self._ws)
        _dds_delete(self._guard)
        return True


def spin(node: Node, executor: Executor | None = None) -> None:
    """Spin one node until SIGINT/SIGTERM, then destroy it and shut down cleanly."""
    ex = executor or Executor()
    ex.add_node(node)
    stop = threading.Event()

    def on_signal(signum: int, frame: Any) -> None:
        stop.set()
        ex.wake()

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        while ok() and not stop.is_set():
            ex.spin_once(0.5)
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        ex.shutdown()
        node.destroy_node()
        shutdown()


# `ros2 node list` sees our nodes: announce them on ros_discovery_info.
discovery_info.install()
