"""/scenario under a hostile neighbour (#22). Its clock: a second /clock writer or a
switch of use_sim_time moved its time; the phase it shows must follow the current time,
the switch is refused on every dualarm node, and a hand-set fault at the last time a
stamp holds goes out instead of crashing the node. Its log: hand-set faults go through
the throttle."""

from __future__ import annotations

import re

import pytest
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import Log, ParameterEvent
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.time import Time as RclpyTime
from rosgraph_msgs.msg import Clock

from dualarm_controller.controller_node import ControllerNode
from dualarm_msgs_util import topics
from dualarm_msgs_util.node_main import spin_until
from dualarm_msgs_util.stamps import MAX_STAMP_NS, NS_PER_S, set_stamp, stamp_ns
from dualarm_sim.scenario_node import ScenarioNode
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import overrides, params_file_args

from ..conftest import STUDY_FILES
from .probe import QOS_ROSOUT

WAIT_S = 10.0
#: The total a throttled line ends with (log_throttle.Report.line).
TOTAL = re.compile(r"(\d+) in total\]$")
P3, P4 = "p3_arm1_joint1_reversed", "p4_arm2_joint1_reversed"


class ClockProbe(Node):
    """Drives /clock, and keeps the scenario node's fault messages and log lines."""

    def __init__(self) -> None:
        super().__init__("clock_probe")
        self.pub_clock = self.create_publisher(Clock, topics.CLOCK.name, topics.CLOCK.qos)
        self.faults: list[ParameterEvent] = []
        self.log: list[str] = []
        self.create_subscription(ParameterEvent, topics.FAULTS.name, self.faults.append,
                                 topics.FAULTS.qos)
        self.create_subscription(Log, "/rosout", self._on_log, QOS_ROSOUT)

    def _on_log(self, msg: Log) -> None:
        if msg.name == "scenario":
            self.log.append(msg.msg)

    def clock(self, t_ns: int) -> None:
        msg = Clock(clock=Time())
        set_stamp(msg.clock, t_ns)
        self.pub_clock.publish(msg)

    def manual(self) -> list[ParameterEvent]:
        return [m for m in self.faults if len(m.changed_parameters)]


@pytest.fixture()
def scenario(spin_nodes) -> tuple[ScenarioNode, ClockProbe]:
    node = ScenarioNode(cli_args=params_file_args(*STUDY_FILES),
                        parameter_overrides=overrides({"use_sim_time": True}))
    probe = ClockProbe()
    spin_nodes(node, probe)
    return node, probe


def _gains(node: ScenarioNode) -> tuple[float, float]:
    return (node.get_parameter("direction.arm1_joint1").value,
            node.get_parameter("direction.arm2_joint1").value)


def _drive(executor, probe: ClockProbe, t_ns: int, done) -> bool:
    """Publish /clock = t_ns until `done()` (a reader may match after the first one)."""
    def publish_and_check() -> bool:
        probe.clock(t_ns)
        return done()
    return spin_until(executor, publish_and_check, WAIT_S)


def test_the_phase_shown_follows_the_current_time_even_back(executor, scenario):
    """A second /clock writer at 1000 s made /scenario announce p2, p3 and p4 at once, and
    at sim time 23.5 s it still showed p4 while the plant was in p3."""
    node, probe = scenario
    assert _drive(executor, probe, 1000 * NS_PER_S, lambda: _gains(node) == (1.0, -1.0))
    assert spin_until(executor, lambda: any(P4 in line for line in probe.log), WAIT_S)
    announced = [line for line in probe.log if "from t =" in line]
    assert len(announced) == 1 and P4 in announced[0], probe.log  # not p2, p3 on the way
    assert _drive(executor, probe, 23_500_000_000, lambda: _gains(node) == (-1.0, 1.0)), (
        _gains(node), probe.log)
    needle = f"sim time went back to t = 23.500 s: phase '{P3}'"
    assert spin_until(executor, lambda: any(needle in line for line in probe.log), WAIT_S)
    # ... and from there on time moves the phases on again.
    assert _drive(executor, probe, 30_010_000_000, lambda: _gains(node) == (1.0, -1.0))
    assert node.internal_errors == 0


@pytest.mark.parametrize("node_class, use_sim_time", [
    (ScenarioNode, True), (SimulatorNode, False), (ControllerNode, True)])
def test_use_sim_time_cannot_be_switched_at_run_time(executor, spin_nodes, node_class,
                                                     use_sim_time):
    """rclpy's TimeSource switches the clock inside its own on-set callback; ours runs
    before it (rclpy calls the last callback added first and stops at a refusal), so the
    refused switch never reaches the clock."""
    node = node_class(cli_args=params_file_args(*STUDY_FILES),
                      parameter_overrides=overrides({"use_sim_time": use_sim_time}))
    client_node = Node("parameter_client")
    spin_nodes(node, client_node)
    client = AsyncParameterClient(client_node, node.get_fully_qualified_name())
    assert spin_until(executor, client.services_are_ready, WAIT_S)
    future = client.set_parameters([Parameter("use_sim_time", value=not use_sim_time)])
    assert spin_until(executor, future.done, WAIT_S)
    (result,) = future.result().results
    assert not result.successful
    assert "use_sim_time is read at start-up" in result.reason, result.reason
    assert node.get_parameter("use_sim_time").value is use_sim_time
    assert node.get_clock().ros_time_is_active is use_sim_time
    same = client.set_parameters([Parameter("use_sim_time", value=use_sim_time)])
    assert spin_until(executor, same.done, WAIT_S)
    assert same.result().results[0].successful  # no change: nothing to refuse


def test_a_fault_set_by_hand_at_the_last_time_a_stamp_holds_goes_out(executor, scenario):
    """/clock = 2**31 - 1 s and 999999999 ns: the onset rounded to 2**31 s as a double, the
    post-set callback raised "fault onset 2147483648.0 s is outside ..." and the value
    was taken but never sent."""
    node, probe = scenario
    assert _drive(executor, probe, MAX_STAMP_NS,
                  lambda: node.get_clock().now().nanoseconds == MAX_STAMP_NS)
    result = node.set_parameters([Parameter("direction.arm1_joint2", value=-0.5)])[0]
    assert result.successful, result.reason
    assert spin_until(executor, probe.manual, WAIT_S), node.internal_errors
    (msg,) = probe.manual()
    assert stamp_ns(msg.stamp) == MAX_STAMP_NS
    assert node.internal_errors == 0


def test_a_hand_set_fault_at_a_time_no_stamp_holds_is_refused(executor, scenario):
    """No /clock carries such a time: the node's clock is set as its TimeSource would."""
    node, probe = scenario
    node.get_clock().set_ros_time_override(RclpyTime(nanoseconds=MAX_STAMP_NS + NS_PER_S))
    result = node.set_parameters([Parameter("direction.arm1_joint2", value=-0.5)])[0]
    assert not result.successful
    assert "direction.arm1_joint2" in result.reason and "no fault message can carry" in (
        result.reason), result.reason
    assert node.get_parameter("direction.arm1_joint2").value == 1.0
    assert not spin_until(executor, probe.manual, 0.5)
    assert node.internal_errors == 0


def test_hand_set_faults_are_logged_through_the_throttle(executor, scenario):
    """Each hand-set fault had a line of its own: a client setting one in a loop flooded
    the log."""
    node, probe = scenario
    sets = 50
    for k in range(sets):
        gain = -0.5 if k % 2 else 0.5
        assert node.set_parameters([Parameter("direction.arm1_joint2", value=gain)])[0].successful
    assert spin_until(executor, lambda: len(probe.manual()) == sets, WAIT_S)
    needle = "fault set by hand at t = "
    def totals() -> list[int]:
        return [int(m[1]) for line in probe.log if needle in line
                and (m := TOTAL.search(line))]

    assert spin_until(executor, lambda: sets in totals(), WAIT_S), probe.log
    lines = [line for line in probe.log if needle in line]
    assert len(lines) <= 3, lines  # the first at once, the rest counted in later ones
