"""The `main`s every entry point shares: init, build, spin, clean errors.

Nodes (`run_node`) and option-driven tools like the recorder (`run_tool`) alike: a
bad parameter, option or file stops them at start-up with exit status 2 and one
line naming the culprit, like the `dualarm` command line.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from . import runtime as rt
from .config import ConfigError

EXIT_CONFIG = 2
ROS_ARGS = "--ros-args"


def run_node(build: Callable[[], Any], args: Sequence[str] | None = None) -> None:
    """Start the middleware with `args` (default sys.argv), build the node, spin it."""
    try:
        rt.init(args=list(args) if args is not None else None)
        wrapper = build()
    except (ConfigError, rt.ParameterError, rt.BackendError, ValueError, OSError) as exc:
        sys.stderr.write(f"error: {str(exc).splitlines()[0] if str(exc) else exc!r}\n")
        rt.shutdown()
        sys.exit(EXIT_CONFIG)
    except KeyboardInterrupt:
        rt.shutdown()
        sys.exit(130)
    rt.spin(wrapper.node)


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
    """Parse a tool's own options (ROS arguments pass through) and run it."""
    ours, ros_args = split_ros_args(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog=prog, description=description)
    add_arguments(parser)
    args = parser.parse_args(ours)
    try:
        return run(args, ros_args)
    except (ConfigError, ValueError, OSError) as exc:
        sys.stderr.write(f"{prog}: error: {str(exc).splitlines()[0]}\n")
        return EXIT_CONFIG


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[threading.Event]:
    """An Event that SIGINT/SIGTERM set while inside; the old handlers come back on exit."""
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in STOP_SIGNALS}
    try:
        yield stop
    finally:
        for s, handler in old.items():
            signal.signal(s, handler)


def ignore_stop_signals() -> None:
    """While finalising (a bag, say), a second Ctrl-C must not interrupt the work."""
    for s in STOP_SIGNALS:
        signal.signal(s, signal.SIG_IGN)
