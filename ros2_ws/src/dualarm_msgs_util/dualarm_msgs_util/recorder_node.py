"""`recorder` / `dualarm record`: record the graph's topics to a rosbag2 bag until stopped.

Runs until SIGINT/SIGTERM or `--duration` (wall seconds), then takes what is still
queued in its readers and finalises the bag, so a stopped recording is always a
readable bag. See bag.Recorder for timestamps and QoS.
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
from .bag import DEFAULT_STORAGE, STORAGES, Recorder, topic_spec
from .config import ConfigError, node_parameters, resolve_path
from .node_main import (
    ignore_stop_signals,
    init_rclpy,
    run_tool,
    stop_on_signals,
)

NODE_NAME = "recorder"
DEFAULT_DESCRIPTION = "config/dualarm.yaml"
SPIN_S = 0.1
#: After a stop, keep taking samples until one poll of this length brings none.
DRAIN_POLL_S = 0.2
def description_arms(path: str | os.PathLike[str] | None) -> list[str]:
    """Arm names of the description (for the ros2_control topics); [] if there is none."""
    try:
        params = node_parameters(resolve_path(path or DEFAULT_DESCRIPTION), NODE_NAME)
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


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--topics", nargs="+", metavar="TOPIC",
                        help="topics to record (default: the graph's topics and every arm's "
                             "/<arm>_effort_controller/commands)")
    parser.add_argument("--storage", choices=sorted(STORAGES), default=DEFAULT_STORAGE,
                        help="bag storage (default mcap, as Jazzy)")
    parser.add_argument("--out", help="new bag folder (default bags/<timestamp>)")
    parser.add_argument("--domain-id", type=int, help="ROS domain id (default ROS_DOMAIN_ID)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds of wall time (default: until SIGINT/SIGTERM)")
    parser.add_argument("--description", help="dual-arm description naming the arms "
                                               f"(default {DEFAULT_DESCRIPTION})")


def _drain(executor: Any, recorder: Recorder) -> None:
    while True:
        before = sum(recorder.counts.values())
        executor.spin_once(DRAIN_POLL_S)
        if sum(recorder.counts.values()) == before:
            return


def run_record(args: argparse.Namespace, ros_args: Sequence[str] = ()) -> int:
    """Record until stopped; the bag is finalised on every exit path."""
    if args.duration is not None and not args.duration > 0:
        raise ValueError(f"--duration must be > 0 s, got {args.duration}")
    specs = selected_topics(args.topics, description_arms(args.description))
    out = Path(args.out or f"bags/{time.strftime('%Y%m%d-%H%M%S')}")
    with stop_on_signals() as stop:
        init_rclpy([sys.argv[0], *ros_args], args.domain_id, SignalHandlerOptions.NO)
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
            while not stop.is_set() and (deadline is None or time.monotonic() < deadline):
                executor.spin_once(SPIN_S)
            _drain(executor, recorder)
        finally:
            ignore_stop_signals()
            try:
                if recorder is not None:
                    recorder.close()
                    total = sum(recorder.counts.values())
                    print(f"bag {out}: {total} messages "
                          + ", ".join(f"{k} {v}" for k, v in recorder.counts.items() if v),
                          file=sys.stderr, flush=True)
            finally:
                if executor is not None:
                    executor.shutdown(SPIN_S * 10)
                rclpy.try_shutdown()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point `recorder`."""
    return run_tool("recorder", __doc__.splitlines()[0], add_record_arguments, run_record, argv)


if __name__ == "__main__":
    sys.exit(main())
