"""A schedule longer than /scenario/faults' latched history (#22 item 1): 60 phases are
120 messages, the topic keeps the last 100 for a late joiner, and the graph study hung
(the simulator waited for a schedule it never completed; the first phase it saw was
p010). /scenario/schedule carries all of it in one latched message."""

from __future__ import annotations

import pytest
from rcl_interfaces.msg import ParameterEvent
from rclpy.node import Node
from rclpy.parameter import Parameter

from dualarm_msgs_util import topics
from dualarm_msgs_util.config import write_parameter_file
from dualarm_msgs_util.node_main import spin_until
from dualarm_sim.scenario import schedule_events
from dualarm_sim.scenario_node import ScenarioNode
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.analysis.assemble import RunAssembler
from dualarm_study.graph_study import lockstep_parameters, run_in_process
from dualarm_study.node_processes import params_file_args
from dualarm_study.spec import load_spec

from .probe import JOINTS
from .scenarios import many_phases_scenario, short_scenario

WAIT_S = 10.0
#: Messages /scenario/faults keeps for a late joiner (topics.QOS_FAULTS).
LATCHED = topics.QOS_FAULTS.depth


def _args(tmp_path, scenario) -> list[str]:
    params = lockstep_parameters(load_spec(scenario), "proposed", readers=1)
    return params_file_args(write_parameter_file(params, tmp_path / "parameters.yaml"))


class LateReader(Node):
    """Reads the schedule as the study's collector does, after the scenario published."""

    def __init__(self) -> None:
        super().__init__("late_reader")
        self.assembler = RunAssembler(JOINTS, 2)
        self.create_subscription(ParameterEvent, topics.FAULTS.name, self.assembler.add_fault,
                                 topics.FAULTS.qos)
        self.create_subscription(ParameterEvent, topics.SCHEDULE.name,
                                 self.assembler.add_schedule, topics.SCHEDULE.qos)

    def indices(self) -> list[int]:
        return sorted(p.index for p in self.assembler.fault_messages)


def test_a_late_joining_simulator_gets_a_schedule_longer_than_the_latched_history(
        tmp_path, executor, spin_nodes):
    args = _args(tmp_path, many_phases_scenario(tmp_path))
    scenario = ScenarioNode(cli_args=args)
    count = len(scenario.events)
    assert count > LATCHED
    spin_nodes(scenario)
    executor.spin_once(0.1)
    simulator, reader = SimulatorNode(cli_args=args), LateReader()  # after the publication
    spin_nodes(simulator, reader)
    assert spin_until(executor, lambda: simulator.core.schedule_complete
                      and reader.indices() == list(range(count)), WAIT_S), (
        len(simulator.core._schedule_seen), reader.indices()[:3])
    assert simulator.core.schedule_expected == count
    # Every message once, as the scenario's own onsets (nothing applied yet: t = 0 is due).
    pending = simulator.core._schedule
    assert [m.index for m in pending] == list(range(count))
    assert [m.onset_s for m in pending] == pytest.approx([t for t, _, _ in scenario.events],
                                                         abs=1e-9)


def test_after_more_hand_set_faults_than_the_history_a_late_reader_gets_the_schedule(
        tmp_path, executor, spin_nodes):
    args = _args(tmp_path, short_scenario(tmp_path))
    scenario = ScenarioNode(cli_args=args)
    spin_nodes(scenario)
    for k in range(LATCHED + 1):
        gain = -0.5 if k % 2 else 0.5
        assert scenario.set_parameters([Parameter("direction.arm2_joint1",
                                                  value=gain)])[0].successful
    executor.spin_once(0.1)
    simulator, reader = SimulatorNode(cli_args=args), LateReader()
    spin_nodes(simulator, reader)
    count = len(scenario.events)
    assert spin_until(executor, lambda: simulator.core.schedule_complete
                      and reader.indices() == list(range(count)), WAIT_S), reader.indices()


def test_a_graph_study_of_60_phases_completes(tmp_path, domain_id):
    scenario = many_phases_scenario(tmp_path)
    spec = load_spec(scenario)
    assert len(schedule_events(spec.timeline)) > LATCHED
    collector = run_in_process(spec, "proposed", domain_id)
    assert collector.complete == collector.expected == 240, collector.received()
    phases = collector.assembler.phases(spec.duration_s)
    assert [(p.name, p.t_start_s, p.direction_change) for p in phases] == [
        (p.name, p.t_start_s, p.direction_change) for p in spec.phases]
