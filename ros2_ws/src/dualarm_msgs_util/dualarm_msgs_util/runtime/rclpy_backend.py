"""The rclpy backend: a thin adapter so nodes written for the runtime are real rclpy Nodes.

Only what differs is adapted: our QoSProfile -> ``rclpy.qos.QoSProfile``, our
ParameterType -> ``Parameter.Type``, rclpy's parameter/argument exceptions ->
``ParameterError`` (still instances of the rclpy exception, so rclpy's internals that
catch them keep working). Argument parsing, parameter files, sim time, timers and
executors are rclpy's own (Jazzy API; checked by tests/packaging/test_rclpy_api.py
against signatures recorded from the rclpy sources).
"""

from __future__ import annotations

import functools
import importlib
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import rclpy
import rclpy.executors
import rclpy.node
import rclpy.qos
from rclpy.parameter import Parameter as RclpyParameter

from .params import ParameterError, ParameterType
from .qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy, as_profile

try:  # rclpy raises these; names are stable across Humble..Jazzy
    from rclpy.exceptions import (
        InvalidParameterTypeException,
        InvalidParameterValueException,
        ParameterAlreadyDeclaredException,
        ParameterNotDeclaredException,
        ParameterUninitializedException,
    )
    _PARAM_EXC: tuple[type[BaseException], ...] = (
        InvalidParameterTypeException, InvalidParameterValueException,
        ParameterAlreadyDeclaredException, ParameterNotDeclaredException,
        ParameterUninitializedException)
except ImportError:  # pragma: no cover - very old rclpy
    _PARAM_EXC = ()


@functools.cache
def _error_class(rclpy_exc: type[BaseException]) -> type[ParameterError]:
    """A ParameterError that is also ``rclpy_exc``: our callers catch ParameterError, and
    rclpy's own ``except`` clauses keep working (its parameter services catch
    ParameterNotDeclaredException from ``node.get_parameter`` for ``ros2 param get``)."""
    return type(rclpy_exc.__name__, (ParameterError, rclpy_exc), {})


def _param_error(message: str, exc: BaseException) -> ParameterError:
    """ParameterError(message), of the dual class when ``exc`` is an rclpy parameter error."""
    if isinstance(exc, _PARAM_EXC):
        return _error_class(type(exc))(message)
    return ParameterError(message)


def to_rclpy_qos(qos: QoSProfile | int) -> rclpy.qos.QoSProfile:
    """Our QoSProfile (or an int depth) -> rclpy's."""
    q = as_profile(qos)
    return rclpy.qos.QoSProfile(
        depth=q.depth,
        history=rclpy.qos.HistoryPolicy.KEEP_ALL if q.history is HistoryPolicy.KEEP_ALL
        else rclpy.qos.HistoryPolicy.KEEP_LAST,
        reliability=rclpy.qos.ReliabilityPolicy.BEST_EFFORT
        if q.reliability is ReliabilityPolicy.BEST_EFFORT
        else rclpy.qos.ReliabilityPolicy.RELIABLE,
        durability=rclpy.qos.DurabilityPolicy.TRANSIENT_LOCAL
        if q.durability is DurabilityPolicy.TRANSIENT_LOCAL
        else rclpy.qos.DurabilityPolicy.VOLATILE,
    )


def _is_rcl_error(exc: BaseException) -> bool:
    return type(exc).__name__ in ("RCLError", "UnknownROSArgsError", "RCLInvalidROSArgsError")


def init(args: Sequence[str] | None = None, domain_id: int | None = None) -> None:
    """rclpy.init; malformed ROS arguments become ParameterError."""
    try:
        rclpy.init(args=args, domain_id=domain_id)
    except Exception as exc:  # noqa: BLE001 - rclpy raises RCLError for bad -p/--params-file
        if _is_rcl_error(exc):
            raise ParameterError(f"invalid ROS arguments: {exc}") from exc
        raise


def ok() -> bool:
    """rclpy.ok()."""
    return rclpy.ok()


def shutdown() -> None:
    """rclpy.try_shutdown() (idempotent)."""
    rclpy.try_shutdown()


def message_type(name: str) -> type:
    """The real rosidl class, e.g. ``sensor_msgs.msg.JointState``."""
    from .typesys import normalize_typename

    pkg, kind, typ = normalize_typename(name).split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), typ)


class Node(rclpy.node.Node):
    """A real rclpy Node that also accepts the runtime's QoSProfile and ParameterType."""

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any,
                         **kwargs: Any) -> Any:
        """rclpy create_publisher, with our QoS converted."""
        if not isinstance(qos_profile, rclpy.qos.QoSProfile):
            qos_profile = to_rclpy_qos(qos_profile)
        return super().create_publisher(msg_type, topic, qos_profile, **kwargs)

    def create_subscription(self, msg_type: Any, topic: str, callback: Callable[[Any], None],
                            qos_profile: Any, **kwargs: Any) -> Any:
        """rclpy create_subscription (``raw=True`` supported natively), QoS converted."""
        if not isinstance(qos_profile, rclpy.qos.QoSProfile):
            qos_profile = to_rclpy_qos(qos_profile)
        return super().create_subscription(msg_type, topic, callback, qos_profile, **kwargs)

    # rclpy's declare_parameter delegates to self.declare_parameters('', [(name, value,
    # descriptor)], ignore_override), so conversion lives in declare_parameters and
    # declare_parameter only maps errors (calling back into declare_parameter from
    # declare_parameters would recurse forever).
    def declare_parameter(self, name: str, value: Any = None, descriptor: Any = None,
                          ignore_override: bool = False) -> Any:
        """rclpy declare_parameter; ParameterType accepted; rclpy errors -> ParameterError."""
        try:
            return super().declare_parameter(name, _to_rclpy_value(value), descriptor,
                                             ignore_override)
        except (*_PARAM_EXC, ValueError, TypeError) as exc:
            raise _param_error(f"parameter '{name}' of node "
                               f"'{self.get_fully_qualified_name()}': {exc}", exc) from exc

    def declare_parameters(self, namespace: str, parameters: Iterable[Any],
                           ignore_override: bool = False) -> list[Any]:
        """rclpy declare_parameters with our ParameterType / tuple defaults converted."""
        entries = [(e[0], _to_rclpy_value(e[1]), *e[2:]) if len(e) > 1 else tuple(e)
                   for e in parameters]
        return super().declare_parameters(namespace, entries, ignore_override)

    def get_parameter(self, name: str) -> Any:
        """rclpy get_parameter; undeclared/uninitialised -> ParameterError."""
        try:
            return super().get_parameter(name)
        except _PARAM_EXC as exc:
            raise _param_error(f"parameter '{name}' of node "
                               f"'{self.get_fully_qualified_name()}': {exc}", exc) from exc

    def undeclared_overrides(self) -> list[str]:
        """Overrides given for this node that it never declared (likely typos)."""
        overrides = getattr(self, "_parameter_overrides", {}) or {}
        return sorted(n for n in overrides if not self.has_parameter(n))


def _to_rclpy_value(value: Any) -> Any:
    """Our ParameterType -> rclpy's Parameter.Type (same numbers); tuples -> lists."""
    if isinstance(value, ParameterType):
        return RclpyParameter.Type(int(value))
    if isinstance(value, tuple):
        return list(value)
    return value


def create_node(name: str, namespace: str = "", parameter_overrides: Any = None,
                args: Sequence[str] | None = None) -> Node:
    """A real rclpy Node (our subclass)."""
    overrides = None
    if parameter_overrides:
        items = parameter_overrides.items() if isinstance(parameter_overrides, dict) else [
            (p.name, p.value) if hasattr(p, "name") else (p[0], p[1]) for p in parameter_overrides]
        overrides = [RclpyParameter(n, value=v) for n, v in items]
    try:
        return Node(name, namespace=namespace or None, parameter_overrides=overrides,
                    cli_args=list(args) if args is not None else None)
    except _PARAM_EXC as exc:
        raise _param_error(f"node '{name}': {exc}", exc) from exc
    except Exception as exc:  # noqa: BLE001
        if _is_rcl_error(exc):
            raise ParameterError(f"node '{name}': invalid ROS arguments: {exc}") from exc
        raise


class Executor:
    """rclpy SingleThreadedExecutor plus the runtime's spin_until/spin_in_background."""

    def __init__(self) -> None:
        self._ex = rclpy.executors.SingleThreadedExecutor()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def add_node(self, node: Any) -> bool:
        """Spin ``node`` too."""
        return self._ex.add_node(node)

    def remove_node(self, node: Any) -> None:
        """Stop spinning ``node``."""
        self._ex.remove_node(node)

    def get_nodes(self) -> list[Any]:
        """Nodes being spun."""
        return list(self._ex.get_nodes())

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """rclpy spin_once (runs at most one callback); returns quietly once the context is
        shut down (Jazzy's SingleThreadedExecutor raises ExternalShutdownException then)."""
        try:
            self._ex.spin_once(timeout_sec=timeout_sec)
        except rclpy.executors.ExternalShutdownException:
            pass

    def spin_until(self, predicate: Callable[[], bool], timeout_sec: float | None = None) -> bool:
        """Spin until ``predicate()`` is true (True) or the timeout passes (False)."""
        deadline = None if timeout_sec is None else time.monotonic() + timeout_sec
        while rclpy.ok() and not predicate():
            left = 0.1 if deadline is None else min(0.1, deadline - time.monotonic())
            if left <= 0:
                break
            self.spin_once(left)
        return predicate()

    def spin(self) -> None:
        """Spin until shutdown."""
        while rclpy.ok() and not self._stop.is_set():
            self.spin_once(0.5)

    def spin_in_background(self) -> threading.Thread:
        """Spin on a daemon thread (tests); stop with shutdown()."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self.spin, daemon=True)
            self._thread.start()
        return self._thread

    def wake(self) -> None:
        """Make a blocked spin_once return early (rclpy wakes on its own guard)."""
        self._ex.wake()

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Stop a background spin and shut the rclpy executor down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_sec)
            self._thread = None
        return self._ex.shutdown(timeout_sec=timeout_sec)


def spin(node: Any, executor: Executor | None = None) -> None:
    """rclpy.spin until SIGINT/SIGTERM, then destroy the node and shut down cleanly."""
    try:
        if executor is None:
            rclpy.spin(node)
        else:
            executor.add_node(node)
            executor.spin()
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
