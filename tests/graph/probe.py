"""The Probe: a plain test node that commands the simulator and reads what it says."""

from __future__ import annotations

import numpy as np
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from dualarm_msgs_util import topics
from dualarm_msgs_util.joint_io import arrays_to_joint_state, joint_state_to_arrays

JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
#: rcl's /rosout profile (rcl_qos_profile_rosout_default): reliable, latched, deep.
QOS_ROSOUT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


class Probe(Node):
    """A test node that sends commands to the simulator, records its states and reads
    every node's log lines from /rosout (rclpy logs through rcutils, not `logging`)."""

    def __init__(self) -> None:
        super().__init__("probe")
        self.pub = self.create_publisher(JointState, topics.EFFORT_COMMANDS.name,
                                         topics.EFFORT_COMMANDS.qos)
        self.states: list[tuple[int, np.ndarray]] = []
        self.log: list[str] = []
        self.create_subscription(JointState, topics.JOINT_STATES.name, self._on_state,
                                 topics.JOINT_STATES.qos)
        self.create_subscription(Log, "/rosout", self._on_log, QOS_ROSOUT)

    def _on_state(self, msg: JointState) -> None:
        q, dq, _, stamp = joint_state_to_arrays(msg, JOINTS)
        self.states.append((stamp, dq))

    def _on_log(self, msg: Log) -> None:
        if msg.name == "simulator":
            self.log.append(msg.msg)

    def logged(self, needle: str) -> bool:
        return any(needle in line for line in self.log)

    def send(self, names, efforts, stamp_ns) -> None:
        """Built by hand: arrays_to_joint_state would refuse the bad commands we send."""
        msg = arrays_to_joint_state(JointState, [], None, stamp_ns=stamp_ns)
        msg.name, msg.effort = list(names), [float(x) for x in efforts]
        self.pub.publish(msg)
