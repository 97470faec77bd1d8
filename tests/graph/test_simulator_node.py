"""The simulator node on real DDS: bad commands, a silent controller, bad parameters."""

from __future__ import annotations

import logging
import subprocess
import sys
import time

import numpy as np
import pytest

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util import topics
from dualarm_msgs_util.joint_io import arrays_to_joint_state, joint_state_to_arrays
from dualarm_sim import simulator_node

JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]


@pytest.fixture()
def node_log():
    """Every line the nodes log, whatever pytest does with stderr."""
    lines: list[str] = []

    class Collect(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            lines.append(record.getMessage())

    handler = Collect()
    logger = logging.getLogger("dualarm")
    logger.addHandler(handler)
    yield lines
    logger.removeHandler(handler)


class Probe:
    """A test node that sends commands to the simulator and records its states."""

    def __init__(self) -> None:
        self.node = rt.create_node("probe")
        self.js = rt.message_type(topics.JOINT_STATES.ros_type)
        self.pub = self.node.create_publisher(self.js, topics.EFFORT_COMMANDS.name,
                                              topics.EFFORT_COMMANDS.qos)
        self.states: list[tuple[int, np.ndarray]] = []
        self.node.create_subscription(self.js, topics.JOINT_STATES.name, self._on_state,
                                      topics.JOINT_STATES.qos)

    def _on_state(self, msg) -> None:
        q, dq, _, stamp = joint_state_to_arrays(msg, JOINTS)
        self.states.append((stamp, dq))

    def send(self, names, efforts, stamp_ns) -> None:
        """Built by hand: arrays_to_joint_state would refuse the bad commands we send."""
        msg = arrays_to_joint_state(self.js, [], None, stamp_ns=stamp_ns)
        msg.name, msg.effort = list(names), [float(x) for x in efforts]
        self.pub.publish(msg)


def test_bad_commands_are_rejected_counted_and_do_not_advance_lockstep(runtime, executor,
                                                                       node_log):
    sim = simulator_node.build({"mode": "lockstep",
                                "scenario_file": "config/study_paper.yaml"})
    probe = Probe()
    executor.add_node(sim.node)
    executor.add_node(probe.node)
    assert executor.spin_until(lambda: probe.states, 10.0)
    stamp = probe.states[0][0]
    probe.send(JOINTS[:5] + ["arm3_joint1"], [0.0] * 6, stamp)      # unknown joint
    probe.send(JOINTS[:5], [0.0] * 5, stamp)                         # missing joint
    probe.send(JOINTS, [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0], stamp)
    probe.send(JOINTS, [0.0, 0.0, 0.0, float("inf"), 0.0, 0.0], stamp)
    assert executor.spin_until(lambda: sum(sim.core.rejected.values()) == 4, 10.0)
    assert sim.core.t_ns == 0, "a rejected command must not advance the simulation"
    assert "rejected effort command (unknown joints ['arm3_joint1'])" in "\n".join(node_log)
    probe.send(JOINTS, [0.0] * 6, stamp)                             # a good one
    assert executor.spin_until(lambda: sim.core.t_ns == 10_000_000, 10.0)


def test_a_silent_controller_gets_the_safe_torque_in_realtime(runtime, executor, node_log):
    sim = simulator_node.build({"mode": "realtime", "command_timeout_s": 0.1,
                                "safe_damping_nm_s_rad": 5.0,
                                "scenario_file": "config/study_paper.yaml"})
    probe = Probe()
    executor.add_node(sim.node)
    executor.add_node(probe.node)
    assert executor.spin_until(lambda: probe.states, 10.0)
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:  # a controller that answers for a while...
        probe.send(JOINTS, [0.0, 8.0, 3.0, 0.0, 9.0, 3.5], probe.states[-1][0])
        executor.spin_once(0.01)
    assert not sim._silent
    assert executor.spin_until(lambda: sim._silent, 5.0)  # ...then stops
    executor.spin_until(lambda: False, 0.2)
    assert "applying the safe torque" in "\n".join(node_log)
    braking = np.clip(-5.0 * sim.core.plant.dq_rad_s, -100.0, 100.0)
    applied = sim.core.step(use_command=False)
    assert applied.safe
    np.testing.assert_allclose(applied.torque_nm, braking, atol=1e-12)


@pytest.mark.parametrize("module, override, needle", [
    ("dualarm_sim.simulator_node", "mode:=fast", "'mode'"),
    ("dualarm_sim.simulator_node", "rate_hz:=-5.0", "'rate_hz'"),
    ("dualarm_controller.controller_node", "law:=pid", "'law'"),
    ("dualarm_sim.scenario_node", "scenario_file:=/nonexistent.yaml", "/nonexistent.yaml"),
])
def test_invalid_parameters_stop_the_node_with_a_named_error(domain_id, module, override,
                                                             needle):
    result = subprocess.run([sys.executable, "-m", module, "--ros-args", "-p", override],
                            capture_output=True, text=True, timeout=120,
                            env={"ROS_DOMAIN_ID": str(domain_id), "PATH": "/usr/bin:/bin"})
    assert result.returncode == 2, result.stderr
    assert needle in result.stderr
    assert "Traceback" not in result.stderr
