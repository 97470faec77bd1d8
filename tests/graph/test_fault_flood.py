"""A neighbour fills the simulator's pending faults (#22 item 2): 1000 valid faults due at
2.1e9 s, then a fault for now. It used to be refused ("1000 fault messages already
wait") while `dualarm fault` said "fault set"; now the flood's latest is pushed out, and
the drops are reported in the log and on /study/events."""

from __future__ import annotations

import json

from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
from rclpy.node import Node
from rclpy.parameter import Parameter as NodeParameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dualarm_msgs_util import topics
from dualarm_msgs_util.node_main import spin_until
from dualarm_sim.simulator import MAX_PENDING_FAULTS
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import params_file_args

from ..conftest import ROBOT_FILES
from .probe import Probe

WAIT_S = 20.0
#: The flood's onset: far beyond any run, within what a stamp holds.
FAR_S = 2_100_000_000
#: Flood messages sent before the simulator takes them (its reader keeps the last 100).
BATCH = 50
#: Deep enough that the writer keeps the whole flood until the simulator took it.
QOS_FLOOD = QoSProfile(depth=2 * MAX_PENDING_FAULTS, reliability=ReliabilityPolicy.RELIABLE,
                       history=HistoryPolicy.KEEP_LAST,
                       durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _gain(name: str, value: float, sec: int) -> ParameterEvent:
    msg = ParameterEvent(node="/neighbour", changed_parameters=[Parameter(
        name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                        double_value=value))])
    msg.stamp.sec = sec
    return msg


def test_a_flood_due_far_ahead_cannot_block_a_fault_due_now(executor, spin_nodes):
    sim = SimulatorNode(cli_args=params_file_args(*ROBOT_FILES),
                        parameter_overrides=[NodeParameter("mode", value="realtime")])
    probe, neighbour = Probe(), Node("neighbour")
    flood = neighbour.create_publisher(ParameterEvent, topics.FAULTS.name, QOS_FLOOD)
    gains: list[float] = []
    events: list[dict] = []

    def on_truth(msg: JointState) -> None:
        gains.extend(v for n, v in zip(msg.name, msg.position, strict=True)
                     if n == "direction_gain/arm1_joint3")

    probe.create_subscription(JointState, topics.GROUND_TRUTH.name, on_truth,
                              topics.GROUND_TRUTH.qos)
    probe.create_subscription(String, topics.STUDY_EVENTS.name,
                              lambda m: events.append(json.loads(m.data)),
                              topics.STUDY_EVENTS.qos)
    spin_nodes(sim, probe, neighbour)
    assert spin_until(executor, lambda: gains, WAIT_S)
    for k in range(MAX_PENDING_FAULTS):
        flood.publish(_gain("direction.arm1_joint1", -1.0, FAR_S + k))
        if k % BATCH == BATCH - 1:  # the reader keeps the last 100: let it take them
            assert spin_until(executor, lambda n=k + 1: sim.core.pending_faults == n, WAIT_S)

    flood.publish(_gain("direction.arm1_joint3", -1.0, 0))  # as `dualarm fault` sets it
    assert spin_until(executor, lambda: gains[-1] == -1.0, WAIT_S), probe.log[-5:]
    assert sim.core.pending_faults == MAX_PENDING_FAULTS - 1  # one out, one in and applied

    assert spin_until(executor, lambda: [e for e in events if e["event"] == "faults_dropped"],
                      WAIT_S)
    dropped = [e for e in events if e["event"] == "faults_dropped"]
    assert dropped[-1]["total"] == 1 and "pushed out" in dropped[-1]["reason"], dropped
    needle = (f"dropped the fault message from '/neighbour' due at t = "
              f"{FAR_S + MAX_PENDING_FAULTS - 1:g} s: pushed out")
    assert spin_until(executor, lambda: probe.logged(needle), WAIT_S), probe.log[-5:]

    # Full again, one due after the whole flood is not kept, and said so too.
    flood.publish(_gain("direction.arm1_joint2", -1.0, FAR_S + 2 * MAX_PENDING_FAULTS))
    assert spin_until(executor, lambda: sim.core.pending_faults == MAX_PENDING_FAULTS, WAIT_S)
    flood.publish(_gain("direction.arm1_joint2", -1.0, FAR_S + 3 * MAX_PENDING_FAULTS))
    assert spin_until(executor, lambda: sum(
        e.get("count", 0) for e in events if e["event"] == "faults_dropped") == 2, WAIT_S), events
    assert sim.intake.faults_dropped == 2 and sim.core.pending_faults == MAX_PENDING_FAULTS
