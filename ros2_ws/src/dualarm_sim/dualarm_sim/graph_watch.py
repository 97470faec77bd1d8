"""The simulator's look for another graph on its domain, and what it does about one.

DDS lets any number of writers share a topic: two dual-arm graphs on one domain
interleave their states and commands and both lose control. So the simulator looks, every
GRAPH_CHECK_PERIOD_S, for writers beyond its own on /joint_states and /clock and beyond
`max_command_writers` on each command topic (dualarm_msgs_util.graph_guard). Found in
its first GRAPH_REFUSAL_WINDOW_S, this simulator is the newcomer and refuses to start;
later the other one is, and this one ignores commands (its safe action holds the arms)
and reports `graph_conflict` on /study/events until the other is gone. While a writer's
node is still being discovered the verdict waits (NameWait), so that a report names it.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

from std_msgs.msg import String

from dualarm_msgs_util import topics
from dualarm_msgs_util.graph_guard import NameWait, conflicts
from dualarm_msgs_util.node_base import GuardedNode

#: How often the simulator looks for another graph's writers on its topics (wall s).
GRAPH_CHECK_PERIOD_S = 0.5
#: A conflict found this soon after start (wall s) makes this simulator the newcomer: it
#: refuses to start. Later, the other one is the newcomer: this one holds the arms.
GRAPH_REFUSAL_WINDOW_S = 5.0


class GraphWatch:
    """The verdict on other graphs for one simulator node (`node.pub_events` reports it)."""

    def __init__(self, node: GuardedNode, arm_names: Sequence[str], max_command_writers: int,
                 started_wall_s: float) -> None:
        self.node = node
        self.started_wall_s = started_wall_s
        #: Why commands are ignored (another graph on the domain), None while alone.
        self.conflict: str | None = None
        #: Holds the verdict on another graph until its writers' nodes are named.
        self.names = NameWait()
        own = {topics.JOINT_STATES.name: 1, topics.CLOCK.name: 1}
        commands = [topics.EFFORT_COMMANDS.name] + [topics.ros2_control_topic(arm).name
                                                    for arm in arm_names]
        self.expected = {**own, **{t: max_command_writers for t in commands}}
        self.own = own

    @property
    def naming(self) -> bool:
        """Another writer is seen and its node is still being named."""
        return self.names.waiting

    @property
    def blocked(self) -> bool:
        """Commands are ignored: another graph is reported, or seen and being named."""
        return self.conflict is not None or self.names.waiting

    def check(self, t_s: float) -> None:
        """One look (at sim time t_s, for the events): refuse to start, or hold until the
        other graph is gone, or take commands again once it is."""
        node = self.node
        now = time.monotonic()
        seen = conflicts(node, self.expected, self.own)
        if not self.names.settled([name for c in seen for name in c.others], now):
            return
        found = "; ".join(map(str, seen)) or None
        if found == self.conflict:
            return
        first_seen_s = self.names.first_seen_s
        if (found and first_seen_s is not None
                and first_seen_s - self.started_wall_s < GRAPH_REFUSAL_WINDOW_S):
            node.refuse_start(f"simulator: another graph is on this domain ({found}); stop "
                              "it or choose another ROS_DOMAIN_ID")
            return
        log = node.get_logger()
        if found:
            log.error(f"another graph is on this domain ({found}): ignoring commands, "
                      "applying the safe action until it is gone")
            event = topics.study_event_json("graph_conflict", t_s, reason=found)
        else:
            log.info("the other graph is gone: taking commands again")
            event = topics.study_event_json("graph_conflict_cleared", t_s)
        self.conflict = found
        node.pub_events.publish(String(data=event))
