"""One graph per domain: find writers that should not be there.

Two `dualarm up` on one domain interleaved their /joint_states and both lost control
within a second. DDS lets any number of writers share a topic, so the graph checks
itself: a node states how many writers it expects on the topics it listens to (and on
those it writes, counting its own), and asks who else is there.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from . import topics
from .errors import GraphConflict

#: rmw's name for an endpoint whose node's information has not been discovered yet.
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
#: How we name such an endpoint's node in a report.
UNNAMED = "a node still being discovered"
#: Topics only one dual-arm graph may write on a domain (its simulator, its controller,
#: its scenario node).
GRAPH_OUTPUTS = (topics.JOINT_STATES.name, topics.CLOCK.name,
                 topics.EFFORT_COMMANDS.name, topics.FAULTS.name)
#: How long a supervisor looks for another graph before starting one (wall s). A new
#: participant usually finds a running graph in 0.1-0.2 s, but about one start in four
#: (16 of 60 on localhost) waits for that graph's next periodic participant
#: announcement, every 3 s in Fast DDS's defaults (the slowest seen: 2.97 s). One period
#: and a margin; the simulator's own check keeps watching after start-up.
DOMAIN_CHECK_S = 3.5
DOMAIN_CHECK_POLL_S = 0.05
#: How long a verdict waits for the node name of a writer already seen (wall s). rmw
#: learns an endpoint from DDS discovery and the node owning it from a separate message
#: (ros_discovery_info); on a loaded machine the name came up to ~0.1 s later (2 of 20
#: tries at load 7). Past this bound the report says the writer is still unnamed.
NAME_DISCOVERY_S = 3.0


def qualified(namespace: str, name: str) -> str:
    if name == UNKNOWN_NODE_NAME:
        return UNNAMED
    return f"{namespace.rstrip('/')}/{name}"


def writers(node: Node, topic: str) -> list[str]:
    """The fully qualified names of the nodes writing ``topic`` (one entry per writer)."""
    return [qualified(i.node_namespace, i.node_name)
            for i in node.get_publishers_info_by_topic(topic)]


@dataclass(frozen=True)
class Conflict:
    """A topic with more writers than expected; ``others`` are the writers not ours."""

    topic: str
    writers: int
    expected: int
    others: tuple[str, ...]

    def __str__(self) -> str:
        return (f"{self.topic} has {self.writers} writers, {self.expected} expected; other: "
                f"{', '.join(self.others)}")


def conflicts(node: Node, expected: Mapping[str, int],
              own: Mapping[str, int]) -> list[Conflict]:
    """The topics with more writers than ``expected`` (ours, counted in ``own``,
    included), naming the others."""
    me = qualified(node.get_namespace(), node.get_name())
    found = []
    for topic, limit in expected.items():
        names = writers(node, topic)
        if len(names) <= limit:
            continue
        others = list(names)
        for _ in range(own.get(topic, 0)):
            if me in others:
                others.remove(me)
        found.append(Conflict(topic, len(names), limit, tuple(sorted(others))))
    return found


class NameWait:
    """Holds a verdict back while a writer already seen has no node name yet.

    A verdict on an endpoint whose node is still being discovered names nobody, and a
    refusal is final: the user is told to stop a graph we cannot name. So the caller
    waits, at most ``bound_s`` from when the other writers first showed up.
    """

    def __init__(self, bound_s: float = NAME_DISCOVERY_S) -> None:
        self.bound_s = bound_s
        #: When other writers were first seen (monotonic s), None while there are none.
        self.first_seen_s: float | None = None
        #: Other writers are there but not all named yet, and the bound has not passed.
        self.waiting = False

    def settled(self, others: Sequence[str], now_s: float) -> bool:
        """Whether a verdict on ``others`` (the other writers' names seen at ``now_s``,
        empty when alone) can be given now."""
        if not others:
            self.first_seen_s = None
        elif self.first_seen_s is None:
            self.first_seen_s = now_s
        self.waiting = (UNNAMED in others and self.first_seen_s is not None
                        and now_s - self.first_seen_s < self.bound_s)
        return not self.waiting


def other_graph(node: Node, window_s: float = DOMAIN_CHECK_S,
                name_bound_s: float = NAME_DISCOVERY_S) -> list[str]:
    """Writers of the graph's outputs already on the domain, looked for during
    ``window_s`` (returns once one shows up and its node is named, waiting up to
    ``name_bound_s`` for the name); empty when the domain is free."""
    deadline = time.monotonic() + window_s
    names_known = NameWait(name_bound_s)
    while True:
        seen = {topic: names for topic in GRAPH_OUTPUTS if (names := writers(node, topic))}
        now = time.monotonic()
        settled = names_known.settled([n for names in seen.values() for n in names], now)
        if (seen and settled) or (not seen and now >= deadline):
            return [f"{topic} written by {', '.join(names)}" for topic, names in seen.items()]
        time.sleep(DOMAIN_CHECK_POLL_S)


def check_domain_free(domain_id: int | None, window_s: float = DOMAIN_CHECK_S) -> None:
    """Raise GraphConflict if another graph writes on ``domain_id`` (None: ROS_DOMAIN_ID).

    For supervisors (`dualarm up`, `dualarm study`) before they start their nodes; uses
    a context of its own, so it can run beside one of the caller's.
    """
    context = rclpy.Context()
    rclpy.init(args=[], domain_id=domain_id, context=context,
               signal_handler_options=SignalHandlerOptions.NO)
    try:
        node = Node("dualarm_domain_check", context=context)
        try:
            found = other_graph(node, window_s)
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
    if found:
        where = f"domain {domain_id}" if domain_id is not None else "this domain"
        raise GraphConflict(f"{where} already has a graph ({'; '.join(found)}): stop it or "
                            "choose another domain id")
