"""The `main`s every entry point shares: init, build, spin, clean errors.

Nodes (`run_node`) and option-driven tools like the recorder (`run_tool`) alike: a
bad parameter, option or file (a DualarmError, errors.py) stops them at start-up with
exit status 2 and one line naming the culprit, like the `dualarm` command line. Any
other exception is a bug: it leaves with its traceback (status 1). SIGINT and SIGTERM
shut rclpy's context down (rclpy installs those handlers in ``rclpy.init``); the spin
then ends and the node is destroyed cleanly.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence

import rclpy
from rclpy.executors import Executor, ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from .dds import participant_defaults
from .errors import ConfigError, DualarmError, GraphConflict

EXIT_CONFIG = 2
EXIT_INTERRUPTED = 130
ROS_ARGS = "--ros-args"
#: The longest a node's spin waits before looking at its context again (s).
SPIN_POLL_S = 0.1
#: Set by a supervisor (`dualarm study`, `dualarm up`) in the environment of the node
#: processes it starts: its pid. A node whose supervisor is gone stops by itself (a
#: SIGKILLed study left its nodes re-parented to init, publishing for ever).
SUPERVISOR_PID_ENV = "DUALARM_SUPERVISOR_PID"
#: How often a supervised node checks that its supervisor is still its parent (s).
SUPERVISOR_POLL_S = 0.2


class NodeConfigError(ConfigError):
    """A node cannot start with the parameters (or ROS arguments) it was given; the
    message names which, and the node."""

    def __init__(self, message: str) -> None:
        super().__init__("", "", message)


class StartRefused(GraphConflict):
    """A running node found it must not go on (another simulator on the domain; it said
    so with GuardedNode.refuse_start): reported like a start-up error, exit 2."""


#: What a node's start-up reports in one line with exit 2: the project's expected
#: failures only. rclpy's parameter exceptions become NodeConfigError where a parameter
#: file or `-p` broke a descriptor (parameters.declare); anything else a constructor
#: raises (a numpy error, rclpy refusing our own default) is a bug with its traceback.
STARTUP_ERRORS: tuple[type[BaseException], ...] = (DualarmError,)


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (rcl errors carry a long trace)."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def init_rclpy(args: Sequence[str] | None, domain_id: int | None = None,
               signals: SignalHandlerOptions = SignalHandlerOptions.ALL) -> None:
    """``rclpy.init``; malformed ROS arguments or a parameter file rcl cannot parse become
    NodeConfigError (rcl says which in the first line of its RCLError).

    ``signals``: NO for a tool that handles SIGINT/SIGTERM itself (stop_on_signals).
    """
    participant_defaults()
    try:
        rclpy.init(args=None if args is None else list(args), domain_id=domain_id,
                   signal_handler_options=signals)
    except RuntimeError as exc:  # rclpy's RCLError/UnknownROSArgsError derive from it
        raise NodeConfigError(f"invalid ROS arguments: {first_line(exc)}") from exc


def spin_node(node: Node, stop: threading.Event) -> None:
    """Spin ``node`` on rclpy's EventsExecutor (rclpy.experimental) until ``stop`` is set.

    It dispatches from rmw event callbacks in C++ instead of rebuilding a wait set in
    Python for every message: bench/bench_executors.py measures a two-process round
    trip at about 60 % of SingleThreadedExecutor's. spin_once is given a timeout on
    purpose: on rclpy 7.1.6 its timers fire only then (its spin() never runs them).
    The loop ends on ``stop``, never by shutting the context down under it: that
    aborted the process (SIGABRT) in tests/graph/test_simulator_node.py.
    """
    executor = EventsExecutor(context=node.context)
    executor.add_node(node)
    try:
        while not stop.is_set() and node.context.ok() and not _refused(node):
            executor.spin_once(timeout_sec=SPIN_POLL_S)
    finally:
        executor.remove_node(node)
        executor.shutdown()


def _refused(node: Node) -> str | None:
    """Why a running node found it must not go on (node_base.GuardedNode.refuse_start)."""
    return getattr(node, "start_refused", None)


def run_node(build: Callable[[], Node], args: Sequence[str] | None = None) -> None:
    """Start rclpy with `args` (default sys.argv), build the node, spin until SIGINT or
    SIGTERM; then destroy the node and shut rclpy down, in that order, and exit 0.

    Bad ROS arguments or parameters (a DualarmError from `build`) and a node that refused
    to go on (another graph on the domain) exit 2 with one line. Any other exception is a
    bug and propagates with its traceback (Python's status 1), the node destroyed first.
    """
    node = None
    with stop_on_signals() as stop:
        try:
            stop_with_supervisor(stop)
            init_rclpy(args, signals=SignalHandlerOptions.NO)
            node = build()
            spin_node(node, stop)
            if _refused(node):
                raise StartRefused(_refused(node))
        except STARTUP_ERRORS as exc:
            if node is not None and not isinstance(exc, StartRefused):
                raise
            sys.stderr.write(f"error: {first_line(exc)}\n")
            rclpy.try_shutdown()
            sys.exit(EXIT_CONFIG)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            ignore_stop_signals()
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()


def supervised_env(env: dict[str, str]) -> dict[str, str]:
    """``env`` for a node process this process supervises: the node stops when we die."""
    return {**env, SUPERVISOR_PID_ENV: str(os.getpid())}


def stop_with_supervisor(stop: threading.Event) -> None:
    """Set ``stop`` once the supervisor named in the environment is no longer our parent.

    A parent-death signal (prctl) fires when the spawning *thread* ends, which may be long
    before its process; polling the parent pid is portable and cannot fire early.
    """
    text = os.environ.get(SUPERVISOR_PID_ENV, "")
    if not text:
        return
    try:
        supervisor = int(text)
    except ValueError:
        raise NodeConfigError(f"{SUPERVISOR_PID_ENV}={text!r}: expected a process id") from None

    def watch() -> None:
        while os.getppid() == supervisor:
            if stop.wait(SUPERVISOR_POLL_S):
                return
        sys.stderr.write(f"supervisor (pid {supervisor}) is gone: stopping\n")
        stop.set()

    threading.Thread(target=watch, name="supervisor-watch", daemon=True).start()


def spin_until(executor: Executor, predicate: Callable[[], bool],
               timeout_s: float | None = None, poll_s: float = 0.05) -> bool:
    """Spin ``executor`` until ``predicate()`` holds (True) or ``timeout_s`` passes (False).

    Returns quietly when the context is shut down (SIGINT through rclpy's handler).
    """
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    while not predicate():
        if not executor.context.ok():
            return predicate()
        left = poll_s if deadline is None else min(poll_s, deadline - time.monotonic())
        if left <= 0:
            return predicate()
        try:
            executor.spin_once(timeout_sec=left)
        except ExternalShutdownException:
            return predicate()
    return True


def take_all(nodes: Sequence[Node]) -> int:
    """Take every message waiting in the nodes' subscriptions and run their callbacks.

    For observers that only listen (the study's collector, its recorder): one pass over
    the readers drains whole batches, where an executor rebuilds its wait set for each
    single message; that overhead, times eleven messages per control period, was the
    lockstep study's bottleneck. Timers and services of these nodes are not served.
    Returns the number of messages taken.
    """
    taken = 0
    for node in nodes:
        for sub in node.subscriptions:
            while True:
                with sub.handle:
                    info = sub.handle.take_message(sub.msg_type, sub.raw)
                if info is None:
                    break
                sub.callback(info[0])
                taken += 1
    return taken


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(our arguments, ROS arguments from `--ros-args` on)."""
    argv = list(argv)
    if ROS_ARGS in argv:
        i = argv.index(ROS_ARGS)
        return argv[:i], argv[i:]
    return argv, []


def run_tool(prog: str, description: str,
             add_arguments: Callable[[argparse.ArgumentParser], None],
             run: Callable[[argparse.Namespace, list[str]], int],
             argv: Sequence[str] | None = None) -> int:
    """Parse a tool's own options (ROS arguments pass through) and run it: a DualarmError
    (a bad option, file or bag; no answer in time) is one line and status 2, anything
    else a bug that propagates with its traceback."""
    ours, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_arguments(parser)
    args = parser.parse_args(ours)
    try:
        return run(args, ros_args)
    except DualarmError as exc:
        sys.stderr.write(f"{prog}: error: {first_line(exc)}\n")
        return EXIT_CONFIG


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: A process ended by signal N exits with 128 + N, as a shell reports it (130, 143).
SIGNAL_EXIT_BASE = 128


class StopEvent(threading.Event):
    """Set by the first SIGINT/SIGTERM; remembers which, so a tool can exit as a shell
    expects (130 after Ctrl-C, 143 after SIGTERM) and say why it stopped."""

    def __init__(self) -> None:
        super().__init__()
        self.signum: int | None = None

    def on_signal(self, signum: int, _frame: object = None) -> None:
        if self.signum is None:
            self.signum = signum
        self.set()

    @property
    def signal_name(self) -> str | None:
        return None if self.signum is None else signal.Signals(self.signum).name

    def exit_status(self) -> int:
        """128 + the signal that stopped the tool, 0 if none did."""
        return 0 if self.signum is None else SIGNAL_EXIT_BASE + self.signum


@contextlib.contextmanager
def stop_on_signals() -> Iterator[StopEvent]:
    """A StopEvent that SIGINT/SIGTERM set while inside; the old handlers come back on exit.

    For tools that own their loop (recorder, replayer): call ``rclpy.init`` with
    ``signal_handler_options=SignalHandlerOptions.NO`` inside, so rclpy leaves these
    handlers alone and the loop decides how to finish (a bag must be closed).
    """
    stop = StopEvent()
    old = {s: signal.signal(s, stop.on_signal) for s in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def ignore_stop_signals() -> None:
    """While finalising (a bag, say), a second Ctrl-C must not interrupt the work."""
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)


class HeldStop:
    """SIGINT/SIGTERM noted instead of acted on, then handed to the handler they would
    have reached (the `dualarm` CLI's raises KeyboardInterrupt) where stopping is safe.

    A handler that raises wherever the signal lands cut `dualarm study`'s clean-up short:
    a Ctrl-C while the node processes were being stopped skipped closing the bag.
    """

    def __init__(self) -> None:
        #: The first stop signal held, None while there is none.
        self.signum: int | None = None
        self._delivered = False
        self._old: dict[int, object] = {}

    def _note(self, signum: int, _frame: object = None) -> None:
        if self.signum is None:
            self.signum = signum

    def hold(self) -> None:
        """Note stop signals from now on (only the main thread can; elsewhere a no-op)."""
        if threading.current_thread() is threading.main_thread():
            self._old = {s: signal.signal(s, self._note) for s in STOP_SIGNALS}

    def deliver(self) -> None:
        """Act on a held signal now, as its old handler would have: call it (it may raise),
        end the process for SIG_DFL, nothing for SIG_IGN. Once; later calls do nothing."""
        if self.signum is None or self._delivered or not self._old:
            return
        self._delivered = True
        handler = self._old[self.signum]
        if callable(handler):
            handler(self.signum, None)
        elif handler in (signal.SIG_DFL, None):
            self.release_handlers()
            signal.raise_signal(self.signum)

    def release_handlers(self) -> None:
        """Put back the old handlers where ours is still installed (a delivered handler
        that installed another, e.g. SIG_IGN for the clean-up, keeps its choice)."""
        for s, handler in self._old.items():
            if signal.getsignal(s) == self._note:
                signal.signal(s, handler)


@contextlib.contextmanager
def held_stop_signals() -> Iterator[HeldStop]:
    """Hold SIGINT/SIGTERM while inside; call ``deliver()`` at the points where a stop may
    act (a study's loop), and a signal still held is delivered on the way out, after the
    clean-up inside has run (node processes stopped, bags closed).

    rclpy must not install its own handlers meanwhile (``SignalHandlerOptions.NO``): they
    would shut the context down under the clean-up.
    """
    held = HeldStop()
    held.hold()
    try:
        yield held
    finally:
        try:
            held.deliver()
        finally:
            held.release_handlers()
