"""`replayer` / `dualarm replay`: publish a bag's topics onto the graph.

Timed: each message at its recorded (sim) timestamp, scaled by `--rate` (1.0 real
time; 0 or inf as fast as possible). `--lockstep`: per recorded state, publish the
/clock sample and the /joint_states sample of that stamp, then wait for the
/effort_commands answering that stamp before the next one, so a controller sees
exactly the recorded inputs whatever its speed. Bytes go out as recorded.

Publishers offer the topic contract's reliability and durability (the bag's offered
QoS for topics outside the contract) with keep-all history: a slow reader applies
back-pressure instead of losing samples.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from . import topics as tp
from .bag import BagContents, read_bag, stamp_reader
from .bag_options import DEFAULT_TIMEOUT_S, add_replay_arguments
from .domains import domain_id_or_env
from .errors import BagError, ConfigError, GraphError
from .node_main import init_rclpy, run_tool, spin_until, stop_on_signals
from .stamps import NS_PER_S
from .topics import HistoryPolicy, QoSProfile, topic_spec

NODE_NAME = "replayer"
SPIN_S = 0.05
#: How long to wait for the last samples to be acknowledged before leaving.
FLUSH_TIMEOUT_S = 5.0
#: Within one stamp: /clock first, /joint_states last (it is what a controller answers).
_FIRST, _MIDDLE, _LAST = 0, 1, 2
LOCKSTEP_TOPICS = (tp.CLOCK.name, tp.JOINT_STATES.name)


def _order(topic: str) -> int:
    if topic == tp.CLOCK.name:
        return _FIRST
    return _LAST if topic == tp.JOINT_STATES.name else _MIDDLE


def _known_spec(name: str) -> tp.TopicSpec | None:
    try:
        return topic_spec(name)
    except ConfigError:  # a topic outside the contract: the bag's own QoS serves
        return None


def _bag_message_class(contents: BagContents, topic: str) -> type:
    """The rosidl class of a recorded topic's type; BagError when it is not installed here
    (a bag from another robot's graph)."""
    ros_type = contents.topics[topic].ros_type
    try:
        return tp.message_class(ros_type)
    except ValueError as exc:  # message_class's own refusals: a name, not a bug
        raise BagError(f"{contents.path}: {topic}: {exc}") from None


def _flush(pub: Any, timeout_s: float) -> bool:
    """Wait until matched reliable readers acknowledged everything; False on timeout."""
    return bool(pub.wait_for_all_acked(Duration(nanoseconds=int(timeout_s * NS_PER_S))))


class Replayer:
    """Publishers for a bag's topics on `node` (spun by the caller's executor).

    Raises:
        BagError: a topic is not in the bag, or its type is not installed here.
        ConfigError: `topics` do not fit `lockstep` (the options are the culprits).
    """

    def __init__(self, node: Any, contents: BagContents,
                 topics: Sequence[str] | None = None, lockstep: bool = False) -> None:
        if topics is None:
            topics = [t for t in LOCKSTEP_TOPICS if t in contents.topics] if lockstep \
                else list(contents.topics)
        if lockstep:  # the options first: they conflict whatever the bag holds
            for need in (tp.JOINT_STATES.name,):
                if need not in topics:
                    raise ConfigError("--lockstep", "", f"replays {need}: add it to --topics")
            if tp.EFFORT_COMMANDS.name in topics:
                raise ConfigError("--lockstep", "", f"waits for the controller's "
                                  f"{tp.EFFORT_COMMANDS.name}; do not replay it")
        missing = [t for t in topics if t not in contents.topics]
        if missing:
            raise BagError(f"{contents.path}: no topic {missing[0]} in the bag (it has: "
                           f"{', '.join(sorted(contents.topics))})")
        self.contents = contents
        self.topics = list(topics)
        self.lockstep = lockstep
        self.node = node
        self.published: dict[str, int] = dict.fromkeys(self.topics, 0)
        #: Topics a reliable reader had not fully acknowledged when the last flush ended.
        self.unacknowledged: list[str] = []
        self.publishers: dict[str, Any] = {}
        for name in self.topics:
            info = contents.topics[name]
            spec = _known_spec(name)
            qos = spec.qos if spec is not None and spec.ros_type == info.ros_type else \
                (info.qos or QoSProfile())
            self.publishers[name] = node.create_publisher(
                _bag_message_class(contents, name), name,
                tp.with_history(qos, HistoryPolicy.KEEP_ALL))
        wanted = set(self.topics)
        self.messages = sorted(((n, t, d) for n, t, d in contents.messages if n in wanted),
                               key=lambda m: (m[1], _order(m[0])))
        self._answered: set[int] = set()
        self._answer_stamp = stamp_reader(tp.EFFORT_COMMANDS.ros_type)
        self._answers = node.create_subscription(
            tp.message_class(tp.EFFORT_COMMANDS.ros_type), tp.EFFORT_COMMANDS.name,
            self._on_answer, tp.EFFORT_COMMANDS.qos, raw=True) if lockstep else None

    def _on_answer(self, data: bytes) -> None:
        assert self._answer_stamp is not None
        self._answered.add(self._answer_stamp(data))

    def subscribers_ready(self) -> bool:
        """Timed: every replayed topic has a subscriber. Lockstep: /joint_states has one
        and someone publishes /effort_commands (a controller may ignore /clock)."""
        if self._answers is not None:
            return (self.publishers[tp.JOINT_STATES.name].get_subscription_count() > 0
                    and self._answers.get_publisher_count() > 0)
        return all(p.get_subscription_count() > 0 for p in self.publishers.values())

    def wait_for_subscribers(self, executor: Any, timeout_s: float) -> bool:
        """Spin until subscribers_ready() or the timeout; returns whether they are."""
        return spin_until(executor, self.subscribers_ready, timeout_s)

    def _publish(self, name: str, data: bytes) -> None:
        self.publishers[name].publish(data)
        self.published[name] += 1

    def play(self, executor: Any, rate: float = 1.0,
             stop: Callable[[], bool] = lambda: False) -> dict[str, int]:
        """Timed replay (rate 0 or inf: as fast as possible); returns counts published."""
        if rate < 0 or math.isnan(rate):
            raise ValueError(f"--rate must be >= 0 (0 or inf: as fast as possible), got {rate}")
        fastest = rate == 0 or math.isinf(rate)
        if not self.messages:
            return self.published
        t0_ns = self.messages[0][1]
        start = time.monotonic()
        for name, t_ns, data in self.messages:
            if stop():
                break
            if not fastest:
                due = start + (t_ns - t0_ns) / NS_PER_S / rate
                while (left := due - time.monotonic()) > 0 and not stop():
                    executor.spin_once(min(left, SPIN_S))
            self._publish(name, data)
        self.flush()
        return self.published

    def play_lockstep(self, executor: Any, timeout_s: float = DEFAULT_TIMEOUT_S,
                      stop: Callable[[], bool] = lambda: False) -> dict[str, int]:
        """Publish each stamp's inputs and wait for the command answering it."""
        for name, t_ns, data in self.messages:
            if stop():
                break
            self._publish(name, data)
            if name != tp.JOINT_STATES.name:
                continue
            if not spin_until(executor, lambda t=t_ns: t in self._answered or stop(),
                              timeout_s) and not stop():
                raise GraphError(
                    f"no {tp.EFFORT_COMMANDS.name} answered the {tp.JOINT_STATES.name} "
                    f"stamped {t_ns / NS_PER_S:.3f} s within {timeout_s:g} s "
                    f"({self.published[name]} states replayed); is a controller running?")
        self.flush()
        return self.published

    @property
    def answered(self) -> set[int]:
        """Stamps (ns) of the /effort_commands received in lockstep."""
        return set(self._answered)

    def flush(self, timeout_s: float = FLUSH_TIMEOUT_S) -> list[str]:
        """Let reliable readers acknowledge the last samples, within one deadline for all
        topics; returns (and keeps in `unacknowledged`) the topics still not acknowledged."""
        deadline = time.monotonic() + timeout_s
        self.unacknowledged = [name for name, pub in self.publishers.items()
                               if not _flush(pub, max(0.0, deadline - time.monotonic()))]
        return self.unacknowledged


def run_replay(args: argparse.Namespace, ros_args: Sequence[str] = ()) -> int:
    """Replay a bag until its end, SIGINT/SIGTERM or a lockstep timeout."""
    domain_id = domain_id_or_env(args.domain_id)
    contents = read_bag(args.bag, args.topics)
    with stop_on_signals() as stop:
        init_rclpy([sys.argv[0], *ros_args], domain_id, SignalHandlerOptions.NO)
        executor = None
        try:
            node = Node(NODE_NAME)
            replayer = Replayer(node, contents, args.topics, args.lockstep)
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            if not replayer.wait_for_subscribers(executor, args.wait):
                if args.lockstep:
                    raise GraphError(f"no controller answering on {tp.JOINT_STATES.name} -> "
                                      f"{tp.EFFORT_COMMANDS.name} after {args.wait:g} s")
                print(f"replayer: not every topic has a subscriber after {args.wait:g} s; "
                      "replaying anyway", file=sys.stderr)
            print(f"replaying {Path(contents.path)}: {len(replayer.messages)} messages on "
                  f"{len(replayer.topics)} topics", file=sys.stderr, flush=True)
            if args.lockstep:
                counts = replayer.play_lockstep(executor, args.timeout, stop.is_set)
            else:
                counts = replayer.play(executor, args.rate, stop.is_set)
            print("published " + ", ".join(f"{k} {v}" for k, v in counts.items()),
                  file=sys.stderr, flush=True)
            if replayer.unacknowledged:
                print(f"replayer: warning: a reader had not acknowledged every sample of "
                      f"{', '.join(replayer.unacknowledged)} after {FLUSH_TIMEOUT_S:g} s; "
                      "it may miss the last ones", file=sys.stderr, flush=True)
        finally:
            if executor is not None:
                executor.shutdown(SPIN_S * 10)
            rclpy.try_shutdown()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point `replayer`."""
    return run_tool("replayer", __doc__.splitlines()[0], add_replay_arguments, run_replay, argv)


if __name__ == "__main__":
    sys.exit(main())
