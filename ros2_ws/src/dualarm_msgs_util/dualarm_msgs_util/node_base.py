"""The base of every dualarm node: throttled warnings, and callbacks that never raise.

A hostile or broken neighbour on the domain must not stop a node with one message or one
call. Every subscription, timer and parameter callback a node wires through `GuardedNode`
runs behind a guard: refused input (any DualarmError) is counted and reported through the
throttle, at most one line per reason per second with counts; any other exception is a
bug, so its traceback is logged (in full the first time for each place and exception
type, then as throttled counts) and the node goes on with its next callback. rclpy's
executors would instead log it and stop the node.

Every dualarm node refuses a run-time change of `use_sim_time`: switching the clock of
a running node moves its time under it.

A node that finds it must not start after all (another graph on the domain) calls
`refuse_start`: the spin ends and the node's main exits 2 with that one line, without
the executor's traceback.
"""

from __future__ import annotations

import functools
import traceback
from collections import Counter
from collections.abc import Callable
from typing import Any

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.subscription import Subscription
from rclpy.timer import Timer

from .errors import DualarmError
from .log_throttle import Report, ThrottledReasons
from .parameters import NODE_OPTIONS
from .stamps import checked_stamp_ns
from .topics import TopicSpec

#: How often the counts the throttle held back are looked at (wall s): a burst that
#: stopped is still reported, at most this long after its reason's period ended.
LOG_FLUSH_PERIOD_S = 0.25
#: The throttle key of every internal error (its place and type are in the line).
INTERNAL_ERROR = "internal error"
CLOCK_TOPIC = "/clock"


def _checked_clock(callback: Callable[[Any], None]) -> Callable[[Any], None]:
    """rclpy's time-source callback, given only clocks a ROS time can hold."""
    def checked(msg: Any) -> None:
        checked_stamp_ns(msg.clock)  # RefusedInput for sec < 0 or nanosec >= 1e9
        callback(msg)
    return checked
#: The parameter rclpy's TimeSource switches a node's clock with (ROS or system time).
USE_SIM_TIME = "use_sim_time"


class GuardedNode(Node):
    """rclpy Node with a per-reason log throttle and guarded callbacks."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """A node whose constructor raises (bad parameters) is destroyed before the error
        leaves it. Left to the garbage collector, its finalisation could come after a new
        node of the same name had started, and took that node's /rosout publisher (named
        by the node) with it: its log lines never arrived."""
        super().__init_subclass__(**kwargs)
        build = cls.__dict__.get("__init__")
        if build is None:
            return

        @functools.wraps(build)
        def init(self: GuardedNode, *args: Any, **kw: Any) -> None:
            try:
                build(self, *args, **kw)
            except BaseException:
                if getattr(self, "_rclpy_node_built", False):  # once, if nested subclasses
                    self._rclpy_node_built = False
                    self.destroy_node()
                raise

        cls.__init__ = init  # type: ignore[method-assign]

    def __init__(self, node_name: str, **kwargs: Any) -> None:
        super().__init__(node_name, **NODE_OPTIONS, **kwargs)
        self._rclpy_node_built = True
        self.reasons = ThrottledReasons()
        #: Refused inputs by throttle key (topic and reason).
        self.refused: Counter[str] = Counter()
        #: Exceptions the guards caught that were no refused input (bugs).
        self.internal_errors = 0
        #: Why this node must not start after all (set by refuse_start), else None.
        self.start_refused: str | None = None
        self._traced: set[tuple[str, str]] = set()
        #: The node's own loops run on the steady wall clock, whatever use_sim_time says.
        self.steady_clock = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(LOG_FLUSH_PERIOD_S, self._flush_log, clock=self.steady_clock)
        # rclpy's own subscriptions (the time source's /clock, with use_sim_time) go behind
        # the guard too: a /clock of a negative time raised inside rclpy and stopped the node.
        for sub in self.subscriptions:
            callback = sub.callback
            if sub.topic_name == CLOCK_TOPIC:
                callback = _checked_clock(callback)
            sub.callback = self.guard(sub.topic_name, callback)
        # Registered after the TimeSource's own callback, so called before it: rclpy calls
        # the last one added first and stops at the first refusal, and the TimeSource
        # switches the clock inside its callback, before the set is decided.
        self.add_on_set_parameters_callback(self._refuse_clock_switch)

    def _refuse_clock_switch(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a run-time change of use_sim_time: it moves the node's time under it (a
        sim time of 23.5 s became the system's 1.7e9 s, and every phase began at once)."""
        current = self.get_parameter(USE_SIM_TIME).value
        for param in params:
            if param.name == USE_SIM_TIME and param.value != current:
                return SetParametersResult(successful=False, reason=(
                    f"{USE_SIM_TIME} is read at start-up: switching the clock of a running "
                    f"node moves its time under it (it is {current}; restart the node with "
                    f"use_sim_time:={param.value})"))
        return SetParametersResult(successful=True)

    # -- throttled log lines ----------------------------------------------------------------
    def note(self, key: str, message: str, count: int = 1, severity: str = "warning") -> None:
        """Log `message` unless its reason `key` (a small fixed set) had a line within the
        last second; the held-back count comes with the next line."""
        report = self.reasons.record(key, message, count, severity)
        if report is not None:
            self._emit(report)

    def _emit(self, report: Report) -> None:
        # One call site per severity: rclpy raises "Logger severity cannot be changed
        # between calls" when one line logs at two levels.
        log = self.get_logger()
        if report.severity == "info":
            log.info(report.line)
        elif report.severity == "error":
            log.error(report.line)
        else:
            log.warning(report.line)

    def _flush_log(self) -> None:
        for report in self.reasons.due():
            self._emit(report)

    # -- guards ------------------------------------------------------------------------------
    def refuse(self, key: str, message: str) -> None:
        """Count a refused input under `key` and report it through the throttle."""
        self.refused[key] += 1
        self.note(key, message)

    def internal_error(self, where: str, exc: BaseException) -> None:
        """A bug in a callback: its traceback once per place and type, then counts."""
        self.internal_errors += 1
        kind = (where, type(exc).__name__)
        if kind not in self._traced:
            self._traced.add(kind)
            self.get_logger().error(f"internal error in {where} (the node goes on):\n"
                                    + "".join(traceback.format_exception(exc)))
        self.note(INTERNAL_ERROR, f"internal error in {where}: {type(exc).__name__}: {exc}",
                  severity="error")

    def guard(self, where: str, callback: Callable[..., Any]) -> Callable[..., None]:
        """`callback` behind a guard: a DualarmError is a refused input of `where`, any
        other exception an internal error; neither leaves the callback."""
        def guarded(*args: Any) -> None:
            try:
                callback(*args)
            except DualarmError as exc:
                kind = getattr(exc, "kind", "invalid")
                self.refuse(f"{where} {kind}", f"refused {where}: {exc}")
            except Exception as exc:  # noqa: BLE001 - the guard's purpose
                self.internal_error(where, exc)
        return guarded

    def subscribe(self, msg_type: type, spec: TopicSpec, callback: Callable[[Any], None],
                  qos: Any = None) -> Subscription:
        """A guarded subscription to the topic `spec` (its QoS unless `qos` is given)."""
        return self.create_subscription(msg_type, spec.name, self.guard(spec.name, callback),
                                        spec.qos if qos is None else qos)

    def every(self, period_s: float, callback: Callable[[], None], name: str,
              clock: Clock | None = None) -> Timer:
        """A guarded timer on the steady clock (or `clock`)."""
        return self.create_timer(period_s, self.guard(name, callback),
                                 clock=self.steady_clock if clock is None else clock)

    def check_parameters_with(self, check: Callable[[list[Parameter]], SetParametersResult]
                              ) -> None:
        """An on-set-parameters callback that refuses the request if it raises."""
        def guarded(params: list[Parameter]) -> SetParametersResult:
            try:
                return check(params)
            except DualarmError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
            except Exception as exc:  # noqa: BLE001 - the guard's purpose
                self.internal_error("the parameter check", exc)
                return SetParametersResult(successful=False,
                                           reason=f"internal error: {type(exc).__name__}: {exc}")
        self.add_on_set_parameters_callback(guarded)

    def apply_parameters_with(self, apply: Callable[[list[Parameter]], None]) -> None:
        """A guarded post-set-parameters callback."""
        self.add_post_set_parameters_callback(self.guard("the parameter update", apply))

    def refuse_start(self, reason: str) -> None:
        """This node must not go on (found from a callback): its main exits 2 with
        `reason` as its one line once the current callback returns."""
        if self.start_refused is None:
            self.start_refused = reason
