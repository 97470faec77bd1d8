"""A typed fault message from a plain rclpy node (no dualarm import) reaches the simulator,
and one with a bad value is refused, naming the field, and changes nothing."""

from __future__ import annotations

import math

import numpy as np
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from dualarm_msgs_util import topics
from dualarm_msgs_util.node_main import spin_until
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import params_file_args

from ..conftest import ROBOT_FILES
from .plain_fault_publisher import PlainFaultPublisher
from .probe import Probe

WAIT_S = 20.0


def test_a_plain_rclpy_fault_message_reaches_the_plant_and_a_bad_one_is_refused(
        executor, spin_nodes):
    sim = SimulatorNode(cli_args=params_file_args(*ROBOT_FILES),
                        parameter_overrides=[Parameter("mode", value="realtime")])
    probe, plain = Probe(), PlainFaultPublisher()
    gains: list[float] = []

    def on_truth(msg: JointState) -> None:
        gains.extend(v for n, v in zip(msg.name, msg.position, strict=True)
                     if n == "direction_gain/arm1_joint1")

    probe.create_subscription(JointState, topics.GROUND_TRUTH.name, on_truth,
                              topics.GROUND_TRUTH.qos)
    spin_nodes(sim, probe, plain)
    assert spin_until(executor, lambda: gains, WAIT_S)
    plain.set_double("direction.arm1_joint1", -0.5)
    assert spin_until(executor, lambda: gains[-1] == -0.5, WAIT_S), gains[-5:]

    plain.set_double("direction.arm1_joint2", math.nan)
    needle = "rejected fault message: /scenario/faults: direction.arm1_joint2: must be finite"
    assert spin_until(executor, lambda: probe.logged(needle), WAIT_S), probe.log[-10:]
    np.testing.assert_array_equal(sim.core.faults.direction_gain, [-0.5] + [1.0] * 5)
    assert sim.core.faults_before(math.inf) is sim.core.faults  # nothing left pending
