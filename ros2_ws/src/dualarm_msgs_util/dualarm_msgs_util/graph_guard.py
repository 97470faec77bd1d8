"""One graph per domain: find writers that should not be there.

Two `dualarm up` on one domain interleaved their /joint_states and both lost control
within a second. DDS lets any number of writers share a topic, so the graph checks
itself: a node states how many writers it expects on the topics it listens to (and on
those it writes, counting its own), and asks who else is there.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import rclpy
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from . import topics

#: rmw's name for an endpoint whose node's information has not been discovered yet.
UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
#: Topics only one dual-arm graph may write on a domain (its simulator, its controller,
#: its scenario node).
GRAPH_OUTPUTS = (topics.JOINT_STATES.name, topics.CLOCK.name,
                 topics.EFFORT_COMMANDS.name, topics.FAULTS.name)
#: How long a supervisor looks for another graph before starting one (wall s). Discovery
#: on localhost usually takes 0.1-0.2 s (up to 2 s seen); the simulator's own check
#: keeps watching after start-up.
DOMAIN_CHECK_S = 1.0
DOMAIN_CHECK_POLL_S = 0.05


def qualified(namespace: str, name: str) -> str:
    if name == UNKNOWN_NODE_NAME:
        return "a node still being discovered"
    return f"{namespace.rstrip('/')}/{name}"


def writers(node: Node, topic: str) -> list[str]:
    """The fully qualified names of the nodes writing ``topic`` (one entry per writer)."""
    return [qualified(i.node_namespace, i.node_name)
            for i in node.get_publishers_info_by_topic(topic)]


def conflicts(node: Node, expected: Mapping[str, int], own: Mapping[str, int]) -> list[str]:
    """A line per topic with more writers than ``expected`` (ours, counted in ``own``,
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
        found.append(f"{topic} has {len(names)} writers, {limit} expected; other: "
                     f"{', '.join(sorted(others))}")
    return found


def other_graph(node: Node, window_s: float = DOMAIN_CHECK_S) -> list[str]:
    """Writers of the graph's outputs already on the domain, looked for during
    ``window_s`` (returns as soon as one shows up); empty when the domain is free."""
    deadline = time.monotonic() + window_s
    while True:
        found = [f"{topic} written by {', '.join(names)}"
                 for topic in GRAPH_OUTPUTS if (names := writers(node, topic))]
        if found or time.monotonic() >= deadline:
            return found
        time.sleep(DOMAIN_CHECK_POLL_S)


class GraphConflict(RuntimeError):
    """Another graph shares this domain; the message names its nodes."""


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
