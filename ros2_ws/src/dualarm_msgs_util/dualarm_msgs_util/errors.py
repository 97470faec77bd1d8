"""The project's expected failures: one base class, and the few kinds callers tell apart.

A `DualarmError` is a failure the code expects and cannot rule out: bad input a user or
a neighbour gave (a file, a parameter, an option, an environment variable, a message, a
bag), or an environment a run cannot use (another graph on the domain, no free domain
id, nodes that did not come up). Its message names the culprit. A tool (the `dualarm`
command line, the recorder, the replayer) reports it in one line and exits 2, and so
does a node at start-up (node_main); a running node refuses the message or request
that raised it and goes on (node_base.GuardedNode).

Anything else raised is a bug and shows its traceback (a tool exits 1), built-in
exceptions included: numpy's LinAlgError is a ValueError, so "any ValueError is bad
input" reported numerical bugs as the user's fault. A function therefore raises one of
these for what its caller cannot rule out, and a built-in (ValueError, RuntimeError) for
a caller that breaks its contract; code that turns a library's exception into one of
these does so only where the input is the culprit (a URDF Pinocchio cannot parse, a
parameter file value rclpy refuses).

    DualarmError
    ├── ConfigError    a file, a node's parameters, an option, an environment variable
    │     └ NodeConfigError (node_main), FaultMessageError (dualarm_sim.faults)
    ├── RefusedInput   a message or request a node refuses; `kind` counts it
    │     └ JointNameError (joint_io), CommandRejected, FaultRejected (dualarm_sim.simulator)
    ├── BagError       a bag that cannot be written or read, or lacks what is asked of it
    └── GraphError     the node graph cannot run as asked (not up, stopped, no answer,
          │            no free domain id)
          ├ GraphConflict  another graph on the domain; └ StartRefused (node_main)
          └ GraphStudyError (dualarm_study.graph_study), retried by the benchmarks
"""

from __future__ import annotations

import os


class DualarmError(Exception):
    """An expected failure; the message names the culprit (one line: the first is shown)."""


class ConfigError(DualarmError):
    """A value from a file, a node's parameters, a command-line option or an environment
    variable is missing, malformed or out of range.

    ``source`` says where it came from (a path, "/simulator parameters", "--out",
    "ROS_DOMAIN_ID"; "" when the message names it), ``field`` the dotted field in it (""
    for the source as a whole); the message is ``source: field: message`` without the
    empty parts.
    """

    def __init__(self, source: str | os.PathLike[str], field: str, message: str) -> None:
        self.source = str(source)
        self.field = field
        self.message = message
        super().__init__(": ".join(part for part in (self.source, field, message) if part))


class RefusedInput(DualarmError):
    """A message or request a node refuses. `kind` is one of a small fixed set of reasons
    (for counting and throttled logging: never built from the input itself)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(message)
        self.kind = kind


class BagError(DualarmError):
    """A bag cannot be written or read (missing, truncated, corrupted, not a rosbag2 bag),
    or it lacks what is asked of it (a topic, the messages a report needs)."""


class GraphError(DualarmError):
    """The node graph cannot run as asked: its nodes did not come up, one stopped, no
    answer came in time (a study, a replay, `dualarm fault`), or no free domain id is
    left. Not the graph's code failing: a node that crashes is a bug."""


class GraphConflict(GraphError):
    """Another graph shares this domain; the message names its nodes."""
