"""The controller checks the spacing of the joint states it answers against its own rate:
a simulator stepping at another rate_hz (or lost states) gets a throttled warning."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import numpy as np
from rcl_interfaces.msg import Log
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from dualarm_controller.controller import ControllerCore
from dualarm_controller.controller_node import ControllerNode
from dualarm_controller.gains import load_controller_config
from dualarm_controller.laws import make_law
from dualarm_msgs_util.node_main import spin_until
from dualarm_msgs_util.stamps import period_ns_of
from dualarm_sim.scenario import load_timeline
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import params_file_args

from ..conftest import CONFIG, ROBOT_FILES, STUDY_FILES

CONTROLLER_RATE_HZ = 100.0
#: A simulator at half the controller's rate: its states come two periods apart.
SIMULATOR_RATE_HZ = 50.0
#: rcl's /rosout profile: reliable, latched, deep.
QOS_ROSOUT = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                        history=HistoryPolicy.KEEP_LAST,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _core(nominal_arms) -> ControllerCore:
    config = load_controller_config(CONFIG / "controller.yaml", 2, 3, law="ssmc")
    timeline = load_timeline(CONFIG / "study_paper.yaml", nominal_arms.joint_names,
                             nominal_arms.description.arm_names)
    law = make_law("ssmc", nominal_arms, config.gains, config.dt_s)
    return ControllerCore(law, timeline.reference, period_ns_of(config.rate_hz))


def test_the_core_names_the_gap_of_a_state_that_is_not_one_period_after_the_last(
        nominal_arms):
    core = _core(nominal_arms)
    q, dq = np.array([np.pi / 2, 0.0, 0.0] * 2), np.zeros(6)
    period = core.period_ns
    assert core.on_state(q, dq, 0).off_period_ns is None          # the first state
    assert core.on_state(q, dq, period).off_period_ns is None     # one period on
    assert core.on_state(q, dq, period).repeated                  # re-sent: no gap at all
    assert core.on_state(q, dq, 3 * period).off_period_ns == 2 * period  # one state lost
    assert core.on_state(q, dq, 4 * period).off_period_ns is None


class RosoutProbe(Node):
    """Every node's log lines from /rosout (rclpy logs through rcutils, not `logging`)."""

    def __init__(self) -> None:
        super().__init__("rosout_probe")
        self.lines: list[tuple[str, str]] = []
        self.create_subscription(Log, "/rosout", lambda m: self.lines.append((m.name, m.msg)),
                                 QOS_ROSOUT)

    def logged(self, node: str, needle: str) -> bool:
        return any(name == node and needle in line for name, line in self.lines)


def test_the_controller_warns_when_the_simulator_runs_at_another_rate(executor):
    """Each node told its own rate (as `dualarm up` did before rate_hz was passed down to
    both): the controller answers, and says the states are two of its periods apart."""
    simulator = SimulatorNode(cli_args=params_file_args(*ROBOT_FILES), parameter_overrides=[
        Parameter("mode", value="lockstep"), Parameter("rate_hz", value=SIMULATOR_RATE_HZ),
        Parameter("graph_check_s", value=0.0)])
    controller = ControllerNode(cli_args=params_file_args(*STUDY_FILES), parameter_overrides=[
        Parameter("rate_hz", value=CONTROLLER_RATE_HZ),
        Parameter("publish_ros2_control", value=False)])
    probe = RosoutProbe()
    nodes = (probe, simulator, controller)
    for node in nodes:
        executor.add_node(node)
    try:
        assert spin_until(executor, lambda: probe.logged(
            "controller", "joint states 20.000 ms apart, not one period of 10.000 ms"), 20.0), \
            probe.lines
        # The warning comes with the answer to the second state; the run goes on.
        assert spin_until(executor, lambda: simulator.core.t_ns
                          > 2 * period_ns_of(SIMULATOR_RATE_HZ), 20.0), simulator.core.t_ns
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()


def _started_line(module: str, params_file, env: dict, needle: str) -> str:
    """Start a node process with the shipped description and scenario and the controller
    file `params_file` as parameter files; its start-up line holding `needle` (the node
    is stopped once it is seen, or when it never comes)."""
    files = params_file_args(CONFIG / "dualarm.yaml", params_file, CONFIG / "study_paper.yaml")
    proc = subprocess.Popen([sys.executable, "-m", module, *files], env=env,
                            stderr=subprocess.PIPE, text=True)
    try:
        for line in proc.stderr:
            if needle in line:
                return line
        return ""
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def test_nodes_given_the_controller_file_take_its_one_rate(tmp_path, domain_id):
    """What the launch file does: ROS loads the controller file's `/**` rate_hz into the
    simulator and the controller (neither opens a file)."""
    text = (CONFIG / "controller.yaml").read_text()
    assert text.count("    rate_hz: 100.0\n") == 1
    params_file = tmp_path / "controller.yaml"
    params_file.write_text(text.replace("    rate_hz: 100.0\n", "    rate_hz: 50.0\n"))
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "ROS_LOG_DIR": str(tmp_path)}
    assert " at 50 Hz" in _started_line("dualarm_sim.simulator_node", params_file, env,
                                        "simulating 6 joints")
    assert " at 50 Hz" in _started_line("dualarm_controller.controller_node", params_file, env,
                                        "law 'proposed'")


def test_a_law_failure_is_reported_once(nominal_arms):
    """The node logs and publishes a law's failure when new_failure() hands it over: once,
    however many states follow."""
    core = _core(nominal_arms)
    q, dq = np.array([np.pi / 2, 0.0, 0.0] * 2), np.zeros(6)
    core.on_state(q, dq, 0)
    assert core.new_failure() is None
    core.law.failure = "Nussbaum gain overflow (|zeta| reached its limit)"
    assert core.new_failure() == core.law.failure
    core.on_state(q, dq, core.period_ns)
    assert core.new_failure() is None
    assert core.failure == core.law.failure  # still readable as the state of the law
