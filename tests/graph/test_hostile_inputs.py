"""Single calls and messages that stopped a node (#22 items 1, 2 and 6), over real DDS
with the nodes in this process: each is refused with a reason and the node goes on."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState

from dualarm_controller.controller_node import ControllerNode
from dualarm_msgs_util import topics
from dualarm_msgs_util.joint_io import JointNameError, joint_state_to_arrays
from dualarm_msgs_util.node_main import spin_until
from dualarm_sim.settings import MAX_COMMAND_AGE_LIMIT_S
from dualarm_sim.simulator import CommandRejected
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import overrides, params_file_args

from ..conftest import STUDY_FILES
from .probe import JOINTS, Probe


class Unreadable(list):
    """A message field whose elements must not be read (only its length): a command
    naming a million joints must be refused from its length alone."""

    def __iter__(self):
        raise AssertionError("an element was read")

    def __getitem__(self, index):
        raise AssertionError("an element was read")


def _set(executor, client, name: str, value) -> tuple[bool, str]:
    future = client.set_parameters([Parameter(name, value=value)])
    assert spin_until(executor, future.done, 10.0)
    (result,) = future.result().results
    return result.successful, result.reason


def test_every_simulator_parameter_value_in_range_is_honoured(executor, spin_nodes):
    """max_command_age_s = 1e300 was in range and killed the realtime simulator with an
    OverflowError; now the range ends where a value can be honoured, and the end is."""
    sim = SimulatorNode(cli_args=params_file_args(*STUDY_FILES),
                        parameter_overrides=overrides({"mode": "realtime"}))
    probe = Probe()
    spin_nodes(sim, probe)
    client = AsyncParameterClient(probe, "/simulator")
    assert spin_until(executor, lambda: client.services_are_ready() and len(probe.states) > 3,
                      20.0)
    ok, reason = _set(executor, client, "max_command_age_s", 1e300)
    assert not ok and "max_command_age_s" in reason, reason
    assert _set(executor, client, "max_command_age_s", MAX_COMMAND_AGE_LIMIT_S)[0]
    assert sim.core.max_command_age_ns == int(MAX_COMMAND_AGE_LIMIT_S * 1e9)
    for name in ("command_timeout_s", "republish_period_s", "hold_decel_rad_s2",
                 "stop_after_s"):
        (descriptor,) = sim.describe_parameters([name])
        (span,) = descriptor.floating_point_range
        assert np.isfinite(span.to_value), name
    # A brake the control rate cannot keep stable is refused like an unstable hold.
    assert _set(executor, client, "safe_action", "brake")[0]
    ok, reason = _set(executor, client, "safe_damping_nm_s_rad", 1e5)
    assert not ok and "unstable" in reason, reason
    seen = len(probe.states)
    assert spin_until(executor, lambda: len(probe.states) > seen + 10, 10.0)  # still stepping


class StateSender(Node):
    """Publishes joint states to the controller and keeps the commands it answers."""

    def __init__(self) -> None:
        super().__init__("state_sender")
        self.states_pub = self.create_publisher(JointState, topics.JOINT_STATES.name,
                                                topics.JOINT_STATES.qos)
        self.answers: list[int] = []
        self.create_subscription(JointState, topics.EFFORT_COMMANDS.name,
                                 lambda m: self.answers.append(
                                     m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                                 topics.EFFORT_COMMANDS.qos)

    def state(self, sec: int, nanosec: int = 0, q: float | None = None,
              dq: float = 0.0) -> None:
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = sec, nanosec
        msg.name = list(JOINTS)
        msg.position = [np.pi / 2, 0.0, 0.0] * 2 if q is None else [q] * 6
        msg.velocity = [dq] * 6
        self.states_pub.publish(msg)


def test_joint_states_the_controller_cannot_answer_are_refused(executor, spin_nodes):
    """stamp.sec = -1 raised ValueError and q = 1e308 a JointNameError out of the
    controller's callback, which stopped it; now each is refused and the next valid
    state is answered."""
    controller = ControllerNode(cli_args=params_file_args(*STUDY_FILES))
    sender = StateSender()
    spin_nodes(controller, sender)
    assert spin_until(executor, lambda: sender.states_pub.get_subscription_count() > 0, 10.0)
    # One at a time: the controller answers only the newest state waiting.
    for k, bad in enumerate([dict(sec=-1), dict(sec=0, nanosec=10**9), dict(sec=0, q=1e308),
                             dict(sec=0, dq=-1e308)]):
        sender.state(**bad)
        assert spin_until(executor, lambda k=k: sum(controller.refused.values()) > k, 10.0), (
            bad, controller.refused)
    sender.state(0)
    assert spin_until(executor, lambda: 0 in sender.answers, 10.0)
    assert controller.internal_errors == 0
    kinds = {key.rpartition(" ")[2] for key in controller.refused}
    assert {"stamp", "state"} <= kinds, controller.refused


def test_huge_commands_are_refused_from_their_length_alone(plant_arms):
    """A wrench or command of a million elements was read element by element before its
    length was checked (626 ms each in the realtime loop)."""
    from dualarm_sim.plant import MultiArmPlant
    from dualarm_sim.simulator import SimulatorCore

    core = SimulatorCore(MultiArmPlant(plant_arms), 10_000_000, 5.0, np.zeros(6))
    with pytest.raises(CommandRejected, match="1000000 joint names"):  # before any is read
        core.offer_command(Unreadable([0] * 10**6), Unreadable([0.0] * 10**6), 0)
    with pytest.raises(CommandRejected, match="1000000 values for 3 joints"):
        core.offer_arm_command(JOINTS[:3], Unreadable([0.0] * 10**6))
    # Duck-typed messages: a rosidl message would read the fields to store them.
    stamp = SimpleNamespace(stamp=SimpleNamespace(sec=0, nanosec=0))
    msg = SimpleNamespace(header=stamp, name=list(JOINTS), position=Unreadable([0.0] * 10**6),
                          velocity=[0.0] * 6, effort=[])
    with pytest.raises(JointNameError, match="1000000 values for 6 names"):
        joint_state_to_arrays(msg, JOINTS)
    many = SimpleNamespace(header=stamp, name=Unreadable(["x"] * 10**6), position=[],
                           velocity=[], effort=[])
    with pytest.raises(JointNameError, match="names 1000000 joints"):
        joint_state_to_arrays(many, JOINTS)
