"""`recorder` / `dualarm record`: record the graph's topics to a rosbag2 bag until stopped.

Runs until SIGINT/SIGTERM or `--duration` (wall seconds). On a signal it stops taking
new samples at once, takes what its readers already hold (at most DRAIN_LIMIT_S, so a
graph that keeps publishing cannot hold it up), finalises the bag and exits within
about a second: status 130 after SIGINT, 143 after SIGTERM (like `dualarm study`), 0 at
the end of `--duration`, with one line saying what the bag kept. Killed outright
(SIGKILL), it leaves a bag flushed up to bag_recorder.FLUSH_INTERVAL_S before the kill,
which `dualarm bag recover` completes. See bag_recorder.Recorder for timestamps and QoS.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from . import topics as tp
from .bag_options import add_record_arguments
from .bag_recorder import Recorder
from .config import DEFAULT_DESCRIPTION_FILE, ConfigError, node_parameters, resolve_path
from .domains import domain_id_or_env
from .node_main import (
    ignore_stop_signals,
    init_rclpy,
    run_tool,
    stop_on_signals,
    take_all,
)
from .topics import topic_spec

NODE_NAME = "recorder"
#: The longest the loop waits for a sample before it looks at the stop flag again (s).
SPIN_S = 0.1
#: After a stop: the most time spent taking what the readers already hold (s; the
#: stop-to-exit goal is 1 s, bench/bench_recorder.py), and how long the readers must
#: stay empty to count as drained (samples published before the signal and still in
#: flight on this machine arrive well within it).
DRAIN_LIMIT_S = 0.4
DRAIN_QUIET_S = 0.05
#: rmw message info key: the writer's send time (ns, system clock).
SOURCE_STAMP = "source_timestamp"


def description_arms(path: str | os.PathLike[str] | None) -> list[str]:
    """Arm names of the description (for the ros2_control topics); [] if there is none."""
    try:
        params = node_parameters(resolve_path(path or DEFAULT_DESCRIPTION_FILE), NODE_NAME)
    except ConfigError:
        if path is not None:
            raise
        return []
    return [str(a) for a in params.get("description", {}).get("arm_names", [])]


def selected_topics(names: Sequence[str] | None, arms: Sequence[str]) -> list[tp.TopicSpec]:
    """The topic specs to record: the named ones, else the graph's and ros2_control's."""
    if names:
        return [topic_spec(n, arms) for n in names]
    return list(tp.GRAPH_TOPICS) + [tp.ros2_control_topic(a) for a in arms]


def _drain(node: Node, stop_ns: int, limit_s: float = DRAIN_LIMIT_S) -> None:
    """Take (and record) what the readers hold of what was sent before `stop_ns` (system
    clock): a reader is done once it hands over a sample sent later, the others once
    they stayed empty for DRAIN_QUIET_S; at most `limit_s` in all, so a graph that keeps
    publishing cannot hold the recorder up."""
    deadline = time.monotonic() + limit_s
    pending = list(node.subscriptions)
    quiet_since = None
    while pending and time.monotonic() < deadline:
        took = False
        for sub in list(pending):
            while True:
                with sub.handle:
                    info = sub.handle.take_message(sub.msg_type, sub.raw)
                if info is None:
                    break
                took = True
                sub.callback(info[0])
                if info[1].get(SOURCE_STAMP, 0) > stop_ns:
                    pending.remove(sub)
                    break
        now = time.monotonic()
        if took or quiet_since is None:
            quiet_since = now
        elif now - quiet_since >= DRAIN_QUIET_S:
            return
        time.sleep(DRAIN_QUIET_S / 5)


def _record_loop(executor: Any, node: Node, recorder: Recorder, stop: Any,
                 deadline: float | None) -> None:
    """Wait for a sample (or SPIN_S), then take every sample queued, until stopped.

    The executor wakes the loop and serves the node's services; the batch take
    (node_main.take_all) keeps up with kHz streams, which one callback per executor
    round does not.
    """
    while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
        executor.spin_once(SPIN_S)
        if not stop.is_set():
            take_all([node])
        recorder.flush_if_due()


def _summary(recorder: Recorder, out: Path, storage: str, stop: Any) -> str:
    counts = ", ".join(f"{k} {v}" for k, v in recorder.counts.items() if v) or "no messages"
    why = f"stopped by {stop.signal_name}" if stop.signal_name else "done"
    return (f"recorder {why}: kept {sum(recorder.counts.values())} messages in {out} "
            f"({storage}, complete): {counts}")


def run_record(args: argparse.Namespace, ros_args: Sequence[str] = ()) -> int:
    """Record until stopped; the bag is finalised on every exit path."""
    if args.duration is not None and not args.duration > 0:
        raise ConfigError("--duration", "", f"must be > 0 s, got {args.duration}")
    domain_id = domain_id_or_env(args.domain_id)
    specs = selected_topics(args.topics, description_arms(args.description))
    out = Path(args.out or f"bags/{time.strftime('%Y%m%d-%H%M%S')}")
    with stop_on_signals() as stop:
        init_rclpy([sys.argv[0], *ros_args], domain_id, SignalHandlerOptions.NO)
        recorder = None
        executor = None
        try:
            node = Node(NODE_NAME)
            recorder = Recorder(node, out, specs, args.storage)
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            print(f"recording {len(specs)} topics to {out} ({args.storage}); stop with Ctrl-C",
                  file=sys.stderr, flush=True)
            deadline = None if args.duration is None else time.monotonic() + args.duration
            _record_loop(executor, node, recorder, stop, deadline)
            _drain(node, time.time_ns())
        finally:
            ignore_stop_signals()
            try:
                if recorder is not None:
                    recorder.close()
                    print(_summary(recorder, out, args.storage, stop), file=sys.stderr,
                          flush=True)
            finally:
                if executor is not None:
                    executor.shutdown(SPIN_S * 10)
                rclpy.try_shutdown()
    return stop.exit_status()


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point `recorder`."""
    return run_tool("recorder", __doc__.splitlines()[0], add_record_arguments, run_record, argv)


if __name__ == "__main__":
    sys.exit(main())
