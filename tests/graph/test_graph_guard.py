"""One graph per domain: a second simulator refuses to start, a running one holds the arms
while another graph writes on its topics, and `up` / `study` check the domain first."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dualarm_msgs_util import graph_guard, topics
from dualarm_msgs_util.node_main import spin_until
from dualarm_sim import graph_watch
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import overrides, params_file_args

from ..conftest import ROBOT_FILES

REPO = Path(__file__).resolve().parents[2]
JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]


class Intruder(Node):
    """Another graph's simulator, as far as DDS can tell: a writer of /joint_states."""

    def __init__(self, name: str = "other_simulator") -> None:
        super().__init__(name)
        self.pub = self.create_publisher(JointState, topics.JOINT_STATES.name,
                                         topics.JOINT_STATES.qos)


def test_conflicts_name_the_other_writer_not_ourselves(executor) -> None:
    me = Intruder("simulator")
    limits = {topics.JOINT_STATES.name: 1}
    assert graph_guard.conflicts(me, limits, {topics.JOINT_STATES.name: 1}) == []
    other = Intruder()
    try:
        assert spin_until(executor, lambda: graph_guard.conflicts(
            me, limits, {topics.JOINT_STATES.name: 1}), 10.0)
        (conflict,) = graph_guard.conflicts(me, limits, {topics.JOINT_STATES.name: 1})
        assert str(conflict).startswith("/joint_states has 2 writers, 1 expected; other: ")
        assert len(conflict.others) == 1
        assert spin_until(executor, lambda: graph_guard.conflicts(
            me, limits, {topics.JOINT_STATES.name: 1})[0].others == ("/other_simulator",),
            10.0)
    finally:
        other.destroy_node()
        me.destroy_node()


def test_a_verdict_waits_for_the_name_of_a_writer_being_discovered() -> None:
    """rmw can know a writer before its node's name (seen under load): a refusal given
    then named nobody. The verdict waits for the name, within its bound."""
    wait = graph_guard.NameWait(bound_s=2.0)
    assert wait.settled([], 10.0) and wait.first_seen_s is None
    assert not wait.settled([graph_guard.UNNAMED], 10.5)
    assert wait.waiting and wait.first_seen_s == 10.5
    assert not wait.settled(["/x", graph_guard.UNNAMED], 12.0)
    assert wait.settled(["/x", "/other_simulator"], 12.1)
    assert not wait.waiting and wait.first_seen_s == 10.5  # when the other graph came
    assert wait.settled([], 13.0) and wait.first_seen_s is None
    assert not wait.settled([graph_guard.UNNAMED], 20.0)
    assert wait.settled([graph_guard.UNNAMED], 22.0)  # the bound: report it unnamed
    assert not wait.waiting


def test_a_second_simulator_refuses_to_start_and_names_the_other(tmp_path, executor,
                                                                 ros_domain) -> None:
    other = Intruder()
    executor.add_node(other)
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain), "ROS_LOG_DIR": str(tmp_path)}
    try:
        done = subprocess.run([sys.executable, "-m", "dualarm_sim.simulator_node",
                               *params_file_args(*ROBOT_FILES), "-p", "mode:=realtime"],
                              cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    finally:
        executor.remove_node(other)
        other.destroy_node()
    assert done.returncode == 2, done.stderr
    assert "another graph is on this domain" in done.stderr
    assert "/other_simulator" in done.stderr
    # One line: the refusal ends the spin, not an exception the executor logs as FATAL.
    assert "Traceback" not in done.stderr and "FATAL" not in done.stderr, done.stderr


def test_a_running_simulator_ignores_commands_while_another_graph_writes(
        executor, monkeypatch) -> None:
    """Mid-run (past the refusal window) the simulator keeps serving but applies the safe
    action; it takes commands again once the other writer has gone."""
    monkeypatch.setattr(graph_watch, "GRAPH_REFUSAL_WINDOW_S", 0.0)
    sim = SimulatorNode(cli_args=params_file_args(*ROBOT_FILES),
                        parameter_overrides=overrides({"mode": "lockstep", "graph_check_s": 0.0}))
    events: list[dict] = []
    listener = Node("listener")
    listener.create_subscription(String, topics.STUDY_EVENTS.name,
                                 lambda m: events.append(json.loads(m.data)),
                                 topics.STUDY_EVENTS.qos)
    listener.create_subscription(JointState, topics.JOINT_STATES.name, lambda m: None,
                                 topics.JOINT_STATES.qos)
    commands = listener.create_publisher(JointState, topics.EFFORT_COMMANDS.name,
                                         topics.EFFORT_COMMANDS.qos)
    for node in (sim, listener):
        executor.add_node(node)
    other = Intruder()
    executor.add_node(other)
    try:
        assert spin_until(executor, lambda: sim.graph.conflict is not None, 10.0)
        assert "/other_simulator" in sim.graph.conflict
        assert spin_until(executor, lambda: any(e["event"] == "graph_conflict"
                                                for e in events), 10.0)
        msg = JointState(name=JOINTS, effort=[0.0] * 6)
        msg.header.stamp.sec = 0
        commands.publish(msg)  # answers the state at t = 0, but must be ignored
        executor.spin_once(0.2)
        assert sim.core.t_ns == 0
        executor.remove_node(other)
        other.destroy_node()
        assert spin_until(executor, lambda: sim.graph.conflict is None, 10.0)
        assert any(e["event"] == "graph_conflict_cleared" for e in events) or spin_until(
            executor, lambda: any(e["event"] == "graph_conflict_cleared" for e in events),
            10.0)
        commands.publish(msg)
        assert spin_until(executor, lambda: sim.core.t_ns > 0, 10.0)
    finally:
        for node in (sim, listener):
            executor.remove_node(node)
            node.destroy_node()


@pytest.mark.parametrize("verb", [["up", "--duration", "1"], ["study", "--controllers", "ssmc"]])
def test_up_and_study_refuse_a_domain_with_a_graph(tmp_path, executor, ros_domain,
                                                  verb) -> None:
    other = Intruder()
    executor.add_node(other)
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path)}
    try:
        done = subprocess.run([sys.executable, "-m", "dualarm_study.cli", *verb,
                               "--domain-id", str(ros_domain), *(
                                   ["--out", str(tmp_path / "run")] if verb[0] == "study"
                                   else [])],
                              cwd=REPO, env=env, capture_output=True, text=True, timeout=120)
    finally:
        executor.remove_node(other)
        other.destroy_node()
    assert done.returncode == 2, done.stderr
    assert f"domain {ros_domain} already has a graph" in done.stderr
    assert "/joint_states written by" in done.stderr
    assert "Traceback" not in done.stderr
