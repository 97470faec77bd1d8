"""Middleware runtime: write a node once, run it on rclpy or on Cyclone DDS.

The API is modelled on rclpy (``init``, ``create_node``, ``spin``, Node methods) so
node code reads like rclpy code. The backend is chosen once per process:
``DUALARM_BACKEND=rclpy|cyclone`` forces it; otherwise rclpy if it imports, else
Cyclone DDS (cyclonedds-python speaking ROS 2 wire conventions).

Example::

    from dualarm_msgs_util import runtime as rt

    rt.init()
    node = rt.create_node("echo")
    JointState = rt.message_type("sensor_msgs/msg/JointState")
    pub = node.create_publisher(JointState, "out", rt.QOS_SYSTEM_DEFAULT)
    node.create_subscription(JointState, "/joint_states", pub.publish, rt.QOS_SYSTEM_DEFAULT)
    rt.spin(node)
"""

from __future__ import annotations

import importlib
import os
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

from .params import Parameter, ParameterError, ParameterType
from .qos import (
    QOS_CLOCK,
    QOS_DEFAULT,
    QOS_LATCHED,
    QOS_SENSOR_DATA,
    QOS_SYSTEM_DEFAULT,
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)

__all__ = [
    "BackendError", "Executor", "Parameter", "ParameterError", "ParameterType", "QoSProfile",
    "ReliabilityPolicy", "HistoryPolicy", "DurabilityPolicy", "QOS_DEFAULT", "QOS_SYSTEM_DEFAULT",
    "QOS_CLOCK", "QOS_SENSOR_DATA", "QOS_LATCHED", "init", "shutdown", "ok", "backend_name",
    "choose_backend", "create_node", "spin", "message_type",
]

BACKENDS = ("rclpy", "cyclone")
_MODULES = {"rclpy": ".rclpy_backend", "cyclone": ".cyclone"}
_active: ModuleType | None = None
_active_name: str | None = None


class BackendError(RuntimeError):
    """The requested middleware backend cannot be used."""


def _rclpy_importable() -> bool:
    try:
        importlib.import_module("rclpy")
    except ImportError:
        return False
    return True


def choose_backend(env: dict[str, str] | None = None,
                   rclpy_available: Callable[[], bool] = _rclpy_importable) -> str:
    """Which backend ``env`` (default os.environ) selects; raise BackendError if unusable."""
    env = os.environ if env is None else env
    want = (env.get("DUALARM_BACKEND") or "auto").strip().lower()
    if want == "auto":
        return "rclpy" if rclpy_available() else "cyclone"
    if want not in BACKENDS:
        raise BackendError(f"DUALARM_BACKEND must be one of rclpy, cyclone, auto; got {want!r}")
    if want == "rclpy" and not rclpy_available():
        raise BackendError(
            "DUALARM_BACKEND=rclpy but 'import rclpy' fails: source a ROS 2 Jazzy install "
            "(source /opt/ros/jazzy/setup.bash) or use DUALARM_BACKEND=cyclone")
    return want


def _backend() -> ModuleType:
    global _active, _active_name
    if _active is None:
        name = choose_backend()
        _active = importlib.import_module(_MODULES[name], __name__)
        _active_name = name
    return _active


def backend_name() -> str:
    """'rclpy' or 'cyclone' (chooses the backend if not done yet)."""
    _backend()
    assert _active_name is not None
    return _active_name


def backend() -> ModuleType:
    """The active backend module (for backend-specific extras, e.g. cyclone.set_graph_hook)."""
    return _backend()


def init(args: Sequence[str] | None = None, domain_id: int | None = None) -> None:
    """Start the middleware. ``args``: argv with ROS args (default sys.argv);
    ``domain_id``: else ROS_DOMAIN_ID, else 0."""
    _backend().init(args=args, domain_id=domain_id)


def ok() -> bool:
    """True between init() and shutdown()."""
    return bool(_backend().ok())


def shutdown() -> None:
    """Destroy all nodes and stop the middleware (safe to call twice)."""
    _backend().shutdown()


def create_node(name: str, namespace: str = "", parameter_overrides: Any = None,
                args: Sequence[str] | None = None) -> Any:
    """A node (rclpy: a real ``rclpy.node.Node``). ``args``: node-specific ROS args;
    ``parameter_overrides``: dict or (name, value) pairs, winning over argv."""
    return _backend().create_node(name, namespace=namespace,
                                  parameter_overrides=parameter_overrides, args=args)


def spin(node: Any, executor: Any = None) -> None:
    """Spin one node until SIGINT/SIGTERM, then destroy it and shut down."""
    _backend().spin(node, executor=getattr(executor, "_impl", executor))


def message_type(name: str) -> type:
    """Message class for ``pkg/msg/Type`` on the active backend."""
    return _backend().message_type(name)


class Executor:
    """Spins several nodes in one thread: add_node, spin_once, spin_until,
    spin_in_background (tests), shutdown."""

    def __init__(self) -> None:
        self._impl = _backend().Executor()

    def add_node(self, node: Any) -> bool:
        """Spin ``node`` too."""
        return bool(self._impl.add_node(node))

    def remove_node(self, node: Any) -> None:
        """Stop spinning ``node``."""
        self._impl.remove_node(node)

    def get_nodes(self) -> list[Any]:
        """Nodes being spun."""
        return list(self._impl.get_nodes())

    def spin_once(self, timeout_sec: float | None = None) -> None:
        """Wait up to ``timeout_sec`` for work and run what is ready."""
        self._impl.spin_once(timeout_sec)

    def spin_until(self, predicate: Callable[[], bool], timeout_sec: float | None = None) -> bool:
        """Spin until ``predicate()`` holds (True) or ``timeout_sec`` passes (False)."""
        return bool(self._impl.spin_until(predicate, timeout_sec))

    def spin(self) -> None:
        """Spin until shutdown."""
        self._impl.spin()

    def spin_in_background(self) -> Any:
        """Spin on a daemon thread; returns the thread. Stop with shutdown()."""
        return self._impl.spin_in_background()

    def wake(self) -> None:
        """Make a blocked spin_once return early."""
        self._impl.wake()

    def shutdown(self, timeout_sec: float | None = None) -> bool:
        """Stop spinning and release resources."""
        return bool(self._impl.shutdown(timeout_sec))

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown(5.0)
