"""Replaying bags onto the graph: timed, as fast as possible, and lockstep into controllers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from dualarm_controller.controller_node import ControllerNode
from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import decode, read_bag
from dualarm_msgs_util.bag_recorder import Recorder
from dualarm_msgs_util.bag_writer import write_messages
from dualarm_msgs_util.errors import ConfigError, GraphError
from dualarm_msgs_util.joint_io import arrays_to_joint_state, joint_state_to_arrays
from dualarm_msgs_util.node_main import spin_until
from dualarm_msgs_util.replayer_node import Replayer
from dualarm_sim.fault_messages import encode
from dualarm_study.node_processes import params_file_args

from ..conftest import STUDY_FILES
from .conftest import cdr, clock, joint_state

JOINTS = ["j1", "j2", "j3"]
PERIOD_NS = 10_000_000
N = 100
WAIT_S = 20.0
#: 1 s of recorded time replayed 20x faster: exercises the timed path quickly.
FAST_RATE = 20.0
REPLAY_STEPS = 150  # 1.5 s of the study: enough for the law's state to matter


def _source_bag(path: Path) -> Path:
    fault = encode(0.5, {"direction.arm1_joint1": -1.0}, complete=False, source="/scenario")
    msgs = [(tp.FAULTS, 0, cdr(fault, tp.FAULTS.ros_type))]
    for i in range(N):
        msgs.append((tp.CLOCK, i * PERIOD_NS, cdr(clock(i, PERIOD_NS), tp.CLOCK.ros_type)))
        msgs.append((tp.JOINT_STATES, i * PERIOD_NS,
                     cdr(joint_state(i, JOINTS, PERIOD_NS), tp.JOINT_STATES.ros_type)))
    return write_messages(path, msgs)


@pytest.mark.parametrize("rate", [float("inf"), FAST_RATE], ids=["fastest", "timed"])
def test_replay_into_a_recorder_gives_the_same_bag(executor: Executor, tmp_path: Path,
                                                   rate: float) -> None:
    source = read_bag(_source_bag(tmp_path / "a"))
    rec_node, rep_node = Node("recorder"), Node("replayer")
    specs = [tp.CLOCK, tp.JOINT_STATES, tp.FAULTS]
    recorder = Recorder(rec_node, tmp_path / "b", specs)
    replayer = Replayer(rep_node, source)
    executor.add_node(rec_node)
    executor.add_node(rep_node)
    assert replayer.wait_for_subscribers(executor, WAIT_S)
    assert replayer.play(executor, rate) == {tp.FAULTS.name: 1, tp.CLOCK.name: N,
                                             tp.JOINT_STATES.name: N}
    assert spin_until(executor, lambda: recorder.counts == replayer.published, WAIT_S)
    recorder.close()
    again = read_bag(tmp_path / "b")
    for spec in (tp.CLOCK, tp.JOINT_STATES):
        assert again.of(spec.name) == source.of(spec.name)  # stamps and bytes
    assert [d for _, d in again.of(tp.FAULTS.name)] == [d for _, d in source.of(tp.FAULTS.name)]


class EchoController:
    """A minimal controller answering each state with effort = -q, stamped like the state."""

    def __init__(self) -> None:
        self.node = Node("echo_controller")
        self.pub = self.node.create_publisher(JointState, tp.EFFORT_COMMANDS.name,
                                              tp.EFFORT_COMMANDS.qos)
        self.seen: list[int] = []
        self.answer = True
        self.node.create_subscription(JointState, tp.JOINT_STATES.name, self._on_state,
                                      tp.JOINT_STATES.qos)

    def _on_state(self, msg: JointState) -> None:
        q, _, _, stamp = joint_state_to_arrays(msg, JOINTS)
        self.seen.append(stamp)
        if self.answer:
            self.pub.publish(arrays_to_joint_state(JointState, JOINTS, None, None, -q, stamp))


def test_lockstep_waits_for_each_answer(executor: Executor, tmp_path: Path) -> None:
    source = read_bag(_source_bag(tmp_path / "a"))
    echo = EchoController()
    replayer = Replayer(Node("replayer"), source, lockstep=True)
    assert replayer.topics == [tp.CLOCK.name, tp.JOINT_STATES.name]
    executor.add_node(echo.node)
    executor.add_node(replayer.node)
    assert replayer.wait_for_subscribers(executor, WAIT_S)
    counts = replayer.play_lockstep(executor, WAIT_S)
    assert counts == {tp.CLOCK.name: N, tp.JOINT_STATES.name: N}
    stamps = [i * PERIOD_NS for i in range(N)]
    assert echo.seen == stamps  # one at a time, in order, none lost
    assert replayer.answered == set(stamps)


def test_lockstep_without_an_answer_times_out_clearly(executor: Executor,
                                                      tmp_path: Path) -> None:
    source = read_bag(_source_bag(tmp_path / "a"))
    echo = EchoController()
    echo.answer = False
    replayer = Replayer(Node("replayer"), source, lockstep=True)
    executor.add_node(echo.node)
    executor.add_node(replayer.node)
    assert replayer.wait_for_subscribers(executor, WAIT_S)
    with pytest.raises(GraphError, match=r"/effort_commands.*0\.000 s"):
        replayer.play_lockstep(executor, timeout_s=0.5)
    with pytest.raises(ConfigError, match="--lockstep: .*/effort_commands"):
        Replayer(replayer.node, read_bag(tmp_path / "a"), [tp.JOINT_STATES.name,
                                                          tp.EFFORT_COMMANDS.name],
                 lockstep=True)


def _replay_into_fresh_controller(executor: Executor, source: Path, out: Path,
                                  law: str) -> dict[str, list[tuple[int, bytes]]]:
    """Lockstep /joint_states into a new controller node; record what it answers."""
    controller = ControllerNode(cli_args=params_file_args(*STUDY_FILES),
                                parameter_overrides=[Parameter("law", value=law)])
    rec_node, rep_node = Node("recorder"), Node("replayer")
    answers = [tp.EFFORT_COMMANDS, tp.CONTROLLER_INTERNALS]
    recorder = Recorder(rec_node, out, answers)
    replayer = Replayer(rep_node, read_bag(source), [tp.JOINT_STATES.name], lockstep=True)
    nodes = [controller, rec_node, rep_node]
    for node in nodes:
        executor.add_node(node)
    try:
        assert spin_until(executor, lambda: replayer.subscribers_ready() and all(
            recorder.publisher_counts().values()), WAIT_S)
        replayer.play_lockstep(executor, WAIT_S)
        assert spin_until(executor, lambda: recorder.counts[tp.CONTROLLER_INTERNALS.name]
                                   == REPLAY_STEPS, WAIT_S)
        recorder.close()
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
    contents = read_bag(out)
    return {s.name: contents.of(s.name) for s in answers}


@pytest.mark.parametrize("law", ["proposed", "ctc"])
def test_replayed_states_reproduce_the_recorded_commands(executor: Executor, tmp_path: Path,
                                                         study_source_bag, law: str) -> None:
    """Record a controller's answers to replayed states, then replay the same states into
    a fresh controller: commands and internals come back byte for byte."""
    source = study_source_bag(law, tmp_path / "states", REPLAY_STEPS)
    first = _replay_into_fresh_controller(executor, source, tmp_path / "first", law)
    second = _replay_into_fresh_controller(executor, source, tmp_path / "second", law)
    assert len(first[tp.EFFORT_COMMANDS.name]) == REPLAY_STEPS
    assert first == second
    # and they are the headless study's commands for those states (same law objects)
    recorded = read_bag(source).of(tp.EFFORT_COMMANDS.name)
    assert [t for t, _ in first[tp.EFFORT_COMMANDS.name]] == [t for t, _ in recorded]
    np.testing.assert_array_equal(_efforts(first[tp.EFFORT_COMMANDS.name]), _efforts(recorded))


def _efforts(msgs: list[tuple[int, bytes]]) -> np.ndarray:
    return np.array([decode(d, tp.EFFORT_COMMANDS.ros_type).effort for _, d in msgs])
