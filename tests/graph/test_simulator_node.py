"""The simulator node on real DDS: bad commands, a silent controller, bad parameters,
hand-set faults; and a controller that waits for every reader of its commands."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState

from dualarm_controller.controller_node import ControllerNode
from dualarm_msgs_util import topics
from dualarm_msgs_util.joint_io import joint_state_to_arrays
from dualarm_msgs_util.node_main import spin_until
from dualarm_sim.scenario_node import ScenarioNode
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.graph_cli import SimulatorStopWatch
from dualarm_study.node_processes import overrides, params_file_args

from ..conftest import REPO, ROBOT_FILES, STUDY_FILES
from .probe import JOINTS, Probe


@pytest.fixture()
def graph(spin_nodes) -> Callable[..., tuple[SimulatorNode, Probe]]:
    """Start a simulator (with the given parameters) and a probe on the executor."""

    def start(params: dict, *extra: Node, files=STUDY_FILES) -> tuple[SimulatorNode, Probe]:
        sim = SimulatorNode(cli_args=params_file_args(*files),
                            parameter_overrides=overrides(params))
        probe = Probe()
        spin_nodes(sim, probe, *extra)
        return sim, probe

    return start


def test_bad_commands_are_rejected_counted_and_do_not_advance_lockstep(executor, graph):
    sim, probe = graph({"mode": "lockstep"})
    assert spin_until(executor, lambda: probe.states, 10.0)
    stamp = probe.states[0][0]
    probe.send(JOINTS[:5] + ["arm3_joint1"], [0.0] * 6, stamp)      # unknown joint
    probe.send(JOINTS[:5], [0.0] * 5, stamp)                         # missing joint
    probe.send(JOINTS, [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0], stamp)
    probe.send(JOINTS, [0.0, 0.0, 0.0, float("inf"), 0.0, 0.0], stamp)
    assert spin_until(executor, lambda: sum(sim.core.rejected.values()) == 4, 10.0)
    assert sim.core.t_ns == 0, "a rejected command must not advance the simulation"
    assert spin_until(executor, lambda: probe.logged(
        "rejected effort command (unknown joints ['arm3_joint1'])"), 10.0), probe.log
    probe.send(JOINTS, [0.0] * 6, stamp)                             # a good one
    assert spin_until(executor, lambda: sim.core.t_ns == 10_000_000, 10.0)


def test_a_tool_joining_after_the_run_ended_learns_that_it_stopped(executor, graph):
    """`dualarm up --duration` hung when a lockstep run ended before its watch was
    discovered (CI, 1.5 s in 0.2 s of wall time): the end is a latched event."""
    sim, probe = graph({"mode": "lockstep", "stop_after_s": 0.05}, files=ROBOT_FILES)
    answered: set[int] = set()

    def answer() -> bool:
        for stamp, _ in probe.states:
            if stamp not in answered:
                answered.add(stamp)
                probe.send(JOINTS, [0.0] * 6, stamp)
        return sim.finished

    assert spin_until(executor, answer, 10.0)
    late = Node("late_watch")
    watch = SimulatorStopWatch(late)
    executor.add_node(late)
    try:
        assert spin_until(executor, lambda: watch.stopped_at_s is not None, 10.0)
        assert watch.stopped_at_s == pytest.approx(0.05)
    finally:
        executor.remove_node(late)
        late.destroy_node()


def test_a_silent_controller_gets_the_safe_torque_in_realtime(executor, graph):
    # A probe on a busy machine answers late: the stamp gate is not what is tested here.
    sim, probe = graph({"mode": "realtime", "command_timeout_s": 0.1,
                        "safe_action": "brake", "safe_damping_nm_s_rad": 5.0,
                        "max_command_age_s": 2.0})
    assert spin_until(executor, lambda: probe.states, 10.0)
    deadline = time.monotonic() + 0.5
    while time.monotonic() < deadline:  # a controller that answers for a while...
        probe.send(JOINTS, [0.0, 8.0, 3.0, 0.0, 9.0, 3.5], probe.states[-1][0])
        executor.spin_once(0.01)
    assert not sim._silent
    assert spin_until(executor, lambda: sim._silent, 5.0)  # ...then stops
    assert spin_until(executor, lambda: probe.logged("applying the safe torque"), 5.0), \
        probe.log
    braking = np.clip(-5.0 * sim.core.plant.dq_rad_s, -100.0, 100.0)
    applied = sim.core.step(use_command=False)
    assert applied.safe
    np.testing.assert_allclose(applied.torque_nm, braking, atol=1e-12)


def test_commands_coming_back_after_the_safe_action_do_not_crash_the_node(executor, graph):
    """rclpy refuses two severities from one logging call site ("Logger severity cannot be
    changed between calls"): the warning on entering the safe action and the info on
    leaving it came from one line, and the simulator died when commands came back."""
    sim, probe = graph({"mode": "realtime", "command_timeout_s": 0.1,
                        "max_command_age_s": 2.0}, files=ROBOT_FILES)
    assert spin_until(executor, lambda: probe.states, 10.0)

    def answer_for(seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            probe.send(JOINTS, [0.0] * 6, probe.states[-1][0])
            executor.spin_once(0.01)

    answer_for(0.3)
    assert spin_until(executor, lambda: probe.logged("no valid command"), 5.0), probe.log
    answer_for(0.5)  # raised out of the simulator's timer before the fix
    assert spin_until(executor, lambda: probe.logged("commands are back"), 5.0), probe.log


def test_hand_set_faults_of_one_request_all_reach_the_plant(executor, graph):
    """A SetParameters request sets its values one by one, so the scenario node forwards
    one partial fault message per value; arriving within one period, each must build on
    the one before (none may undo another)."""
    scenario = ScenarioNode(cli_args=params_file_args(*STUDY_FILES),
                            parameter_overrides=overrides({"use_sim_time": True}))
    sim, probe = graph({"mode": "lockstep",
                        "wait_for_scenario": True}, scenario)
    assert spin_until(executor, lambda: probe.states, 10.0)
    client = AsyncParameterClient(probe, "/scenario")
    assert spin_until(executor, client.services_are_ready, 10.0)
    future = client.set_parameters([Parameter("direction.arm1_joint1", value=-1.0),
                                    Parameter("wrench.arm2.force_n", value=[0.0, 0.0, 10.0]),
                                    Parameter("mass_scale.arm1", value=1.5)])
    assert spin_until(executor, future.done, 10.0)
    assert all(r.successful for r in future.result().results)

    def all_three_pending() -> bool:
        pending = sim.core.faults_before(sim.core.t_s)  # what the next period applies
        return (pending.direction_gain[0] == -1.0 and pending.mass_scale[0] == 1.5
                and pending.wrench_world[1, 2] == 10.0)

    assert spin_until(executor, all_three_pending, 10.0), probe.log
    probe.send(JOINTS, [0.0] * 6, probe.states[-1][0])
    assert spin_until(executor, lambda: sim.core.t_ns == 10_000_000, 10.0)
    faults = sim.core.faults
    assert faults.direction_gain[0] == -1.0
    assert list(faults.wrench_world[1, :3]) == [0.0, 0.0, 10.0]
    assert faults.mass_scale[0] == 1.5


def test_the_controller_answers_once_every_command_reader_is_matched(executor, graph):
    """A reader of /effort_commands matched late (another process, discovered late) would
    miss the first commands for good: the controller holds its answers until it has
    ``min_command_subscribers`` readers, and the simulator re-sends the unanswered state."""
    controller = ControllerNode(cli_args=params_file_args(*STUDY_FILES),
                                parameter_overrides=overrides({
                                    "publish_ros2_control": False,
                                    "min_command_subscribers": 2}))
    # The probe is a second writer of commands (it never sends here): expected.
    sim, probe = graph({"mode": "lockstep",
                        "min_state_subscribers": 2, "republish_period_s": 0.05,
                        "max_command_writers": 2}, controller)
    assert spin_until(executor, lambda: len(probe.states) >= 3, 10.0)  # re-sent, unanswered
    assert sim.core.t_ns == 0
    stamps: list[int] = []
    probe.create_subscription(JointState, topics.EFFORT_COMMANDS.name,
                              lambda m: stamps.append(joint_state_to_arrays(
                                  m, JOINTS, require=("effort",))[3]),
                              topics.EFFORT_COMMANDS.qos)
    probe.create_subscription(JointState, topics.CONTROLLER_INTERNALS.name, lambda m: None,
                              topics.CONTROLLER_INTERNALS.qos)
    assert spin_until(executor, lambda: len(stamps) >= 10, 10.0)
    assert stamps[0] == 0 and sim.core.t_ns > 0  # the late reader missed nothing


@pytest.mark.parametrize("module, override, needle", [
    ("dualarm_sim.simulator_node", "mode:=fast", "'mode'"),
    ("dualarm_sim.simulator_node", "rate_hz:=-5.0", "rate_hz out of range"),
    # A rule for the controller alone: the controller file's `controller:` law outranks
    # a plain `-p law:=...` (a `/**` rule, for every node).
    ("dualarm_controller.controller_node", "controller:law:=pid", "'law'"),
    ("dualarm_sim.scenario_node", "scenario.duration_s:=-1.0", "scenario"),
])
def test_invalid_parameters_stop_the_node_with_a_named_error(tmp_path, domain_id, module,
                                                             override, needle):
    # A bare environment; rcl's logging needs a directory (else HOME, which is unset here).
    env = {"ROS_DOMAIN_ID": str(domain_id), "PATH": "/usr/bin:/bin",
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOG_DIR": str(tmp_path)}
    result = subprocess.run([sys.executable, "-m", module, *params_file_args(*STUDY_FILES),
                             "-p", override],
                            capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 2, result.stderr
    assert needle in result.stderr
    assert "Traceback" not in result.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
@pytest.mark.parametrize("script", ["simulator", "controller", "scenario"])
def test_a_node_stops_cleanly_on_a_signal(tmp_path, domain_id, script, sig) -> None:
    """Ctrl-C and SIGTERM shut the context down: the node exits 0, no traceback."""
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id), "ROS_LOG_DIR": str(tmp_path)}
    exe = Path(sys.executable).with_name(script)
    args = params_file_args(*STUDY_FILES) + (["-p", "mode:=realtime"]
                                             if script == "simulator" else [])
    proc = subprocess.Popen([str(exe), *args], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + 30
    out = ""
    while "] [" + script not in out and time.monotonic() < deadline:  # its first log line
        line = proc.stdout.readline()
        if not line:
            break
        out += line
    proc.send_signal(sig)
    try:
        rest, _ = proc.communicate(timeout=10)
    finally:
        proc.kill()
    assert proc.returncode == 0, out + rest
    assert "Traceback" not in out + rest
