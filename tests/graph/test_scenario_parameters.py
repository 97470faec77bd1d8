"""The fault state as the scenario node's parameters: the schedule sets them, a value set
by hand reaches the simulator from its next period and holds until the next phase, and
bad values are refused with a reason, changing nothing."""

from __future__ import annotations

import math

import pytest
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from dualarm_controller.controller_node import ControllerNode
from dualarm_msgs_util.config import write_parameter_file
from dualarm_msgs_util.node_main import spin_until
from dualarm_sim.scenario_node import ScenarioNode
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.graph_study import lockstep_parameters
from dualarm_study.node_processes import params_file_args
from dualarm_study.spec import load_spec

from .scenarios import short_scenario


@pytest.fixture
def graph(tmp_path, executor):
    """scenario, controller and simulator on one executor, lockstep over a 6 s scenario."""
    params = lockstep_parameters(load_spec(short_scenario(tmp_path)), "proposed", readers=1)
    args = params_file_args(write_parameter_file(params, tmp_path / "parameters.yaml"))
    scenario = ScenarioNode(cli_args=args)
    controller = ControllerNode(cli_args=args)
    simulator = SimulatorNode(cli_args=args)
    for node in (scenario, controller, simulator):
        executor.add_node(node)
    yield scenario, simulator
    for node in (scenario, controller, simulator):
        executor.remove_node(node)
        node.destroy_node()


def _run_to(executor, simulator, t_s: float) -> None:
    assert spin_until(executor, lambda: simulator.core.t_s >= t_s, 60.0)



def test_schedule_shows_the_fault_in_force(graph, executor) -> None:
    scenario, simulator = graph
    assert scenario.get_parameter("direction.arm1_joint1").value == 1.0
    assert scenario.get_parameter("wrench.arm2.force_n").value == [0.0, 0.0, 0.0]
    assert scenario.get_parameter("mass_scale.arm2").value == pytest.approx(1.2)
    _run_to(executor, simulator, 2.2)  # external_force phase: 2..4 s
    spin_until(executor, lambda: scenario.get_parameter("wrench.arm2.force_n").value[2] > 0, 5)
    assert scenario.get_parameter("wrench.arm2.force_n").value == [0.0, 0.0, 10.0]
    _run_to(executor, simulator, 4.2)  # arm1_joint1_reversed from 4 s
    spin_until(executor, lambda: scenario.get_parameter("direction.arm1_joint1").value < 0, 5)
    assert scenario.get_parameter("direction.arm1_joint1").value == -1.0
    assert scenario.get_parameter("wrench.arm2.force_n").value == [0.0, 0.0, 0.0]


def test_hand_set_fault_acts_next_period_and_holds_until_the_next_phase(graph, executor):
    scenario, simulator = graph
    _run_to(executor, simulator, 0.5)
    result = scenario.set_parameters([Parameter("direction.arm2_joint2", value=-1.0)])[0]
    assert result.successful, result.reason
    t_set = simulator.core.t_s
    _run_to(executor, simulator, t_set + 0.05)
    assert simulator.core.faults.direction_gain[simulator.core.joint_names.index(
        "arm2_joint2")] == -1.0
    _run_to(executor, simulator, 1.9)  # still the nominal phase: the hand-set fault holds
    assert simulator.core.faults.direction_gain[4] == -1.0
    _run_to(executor, simulator, 2.1)  # the next scheduled phase replaces it
    assert simulator.core.faults.direction_gain[4] == 1.0
    assert simulator.core.faults.wrench_world[1, 2] == 10.0


def test_a_partial_wrench_keeps_the_other_half(graph, executor) -> None:
    scenario, simulator = graph
    _run_to(executor, simulator, 0.3)
    assert scenario.set_parameters([Parameter("wrench.arm1.torque_nm",
                                              value=[0.0, 0.5, 0.0])])[0].successful
    assert scenario.set_parameters([Parameter("wrench.arm1.force_n",
                                              value=[1.0, 0.0, 0.0])])[0].successful
    _run_to(executor, simulator, simulator.core.t_s + 0.05)
    assert simulator.core.faults.wrench_world[0].tolist() == [1.0, 0.0, 0.0, 0.0, 0.5, 0.0]


#: rclpy's own reason for a double outside its descriptor's range (checked before ours).
OUT_OF_RANGE = "out of range"


@pytest.mark.parametrize(("name", "value", "why"), [
    ("direction.arm1_joint1", math.nan, "value: nan"),
    ("direction.arm1_joint1", math.inf, "value: inf"),
    ("direction.arm1_joint1", 0.0, "zero"),
    ("direction.arm1_joint1", -1e-300, "practically uncontrollable"),
    ("direction.arm1_joint1", 11.0, OUT_OF_RANGE),
    ("friction.arm2_joint3.coulomb_nm", -0.1, OUT_OF_RANGE),
    ("friction.arm2_joint3.coulomb_nm", math.inf, "value: inf"),
    ("friction.arm2_joint3.epsilon_rad_s", 0.0, OUT_OF_RANGE),
    ("friction.arm2_joint3.epsilon_rad_s", math.inf, "finite"),  # inf ends its range: ours
    ("wrench.arm2.force_n", [0.0, 0.0, 1500.0], "1000 N"),  # rclpy: no range on arrays
    ("wrench.arm2.force_n", [0.0, 0.0], "3"),
    ("wrench.arm2.torque_nm", [800.0, 0.0, 800.0], "1000 N*m"),
    ("mass_scale.arm1", -1.0, OUT_OF_RANGE),
])
def test_bad_values_are_refused_with_a_reason(graph, executor, name, value, why) -> None:
    scenario, simulator = graph
    before = scenario.get_parameter(name).value
    result = scenario.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful
    assert name.split(".")[1] in result.reason and why in result.reason, result.reason
    assert scenario.get_parameter(name).value == before


def test_unknown_joint_is_refused(graph) -> None:
    scenario, _ = graph
    from rclpy.exceptions import ParameterNotDeclaredException

    with pytest.raises(ParameterNotDeclaredException):
        scenario.set_parameters([Parameter("direction.arm3_joint1", value=-1.0)])


#: The range each fault parameter is described with, as the scenario file's rules bound it.
RANGES = {
    "direction.arm1_joint1": (-1.0, 1.0),
    "friction.arm2_joint3.viscous_nm_s_rad": (0.0, 1e12),
    "friction.arm2_joint3.coulomb_nm": (0.0, 1e12),
    "friction.arm2_joint3.epsilon_rad_s": (1e-12, math.inf),
    "wrench.arm1.force_n": (-1000.0, 1000.0),
    "wrench.arm1.torque_nm": (-1000.0, 1000.0),
    "mass_scale.arm2": (1e-3, 1e3),
}


def test_fault_parameters_are_described_with_their_ranges(graph, executor) -> None:
    """describe_parameters over the parameter service: a description and its range for
    every fault parameter (they had descriptions only)."""
    scenario, _ = graph
    client_node = Node("describer")
    executor.add_node(client_node)
    try:
        client = AsyncParameterClient(client_node, "/scenario")
        assert spin_until(executor, client.services_are_ready, 10.0)
        names = sorted(scenario._fault_values)
        future = client.describe_parameters(names)
        assert spin_until(executor, future.done, 10.0)
        described = {d.name: d for d in future.result().descriptors}
    finally:
        executor.remove_node(client_node)
        client_node.destroy_node()
    assert set(described) == set(names)
    for name, d in described.items():
        assert d.description and len(d.floating_point_range) == 1, name
    for name, (low, high) in RANGES.items():
        (bounds,) = described[name].floating_point_range
        assert (bounds.from_value, bounds.to_value, bounds.step) == (low, high, 0.0), name
