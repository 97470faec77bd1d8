"""Nodes take their configuration as ROS parameter trees that rcl loads from parameter
files: the shipped files reach a node as our loader reads them, a node without its tree
stops with one line saying how to give it, and a tree cannot be changed at run time."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from dualarm_controller.controller_node import ControllerNode
from dualarm_msgs_util.config import node_parameters, unflatten
from dualarm_msgs_util.node_main import NodeConfigError, spin_until
from dualarm_msgs_util.parameters import NODE_OPTIONS, READ_AT_START
from dualarm_sim.scenario_node import ScenarioNode
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import params_file_args
from dualarm_study.sweep.cases import case_parameters, draw_cases, write_case_scenario
from dualarm_study.sweep.config import load_sweep_config

from ..conftest import CONFIG, ROBOT_FILES, STUDY_FILES

#: Parameters rclpy declares on every node itself.
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}
DESCRIPTION = CONFIG / "dualarm.yaml"
CONTROLLER = CONFIG / "controller.yaml"
SCENARIO = CONFIG / "study_paper.yaml"
WAIT_S = 10.0


@pytest.mark.parametrize("path", sorted(p for p in CONFIG.glob("*.yaml")
                                        if p.name != "sweep.yaml"), ids=lambda p: p.name)
def test_rcl_loads_each_shipped_file_as_our_loader_reads_it(ros_domain, path: Path):
    """A node's view (`/**` and its own section): every tree, every type."""
    name = "simulator" if path.name == "simulator.yaml" else "controller"
    node = Node(name, cli_args=params_file_args(path), **NODE_OPTIONS)
    try:
        given = {name: param.value for name, param in node.get_parameters_by_prefix("").items()
                 if name not in RCLPY_OWN}
        assert unflatten(given) == node_parameters(path, name)
    finally:
        node.destroy_node()


@pytest.mark.parametrize("module, files, line", [
    ("dualarm_sim.simulator_node", [DESCRIPTION],
     "simulator: no rate_hz parameter: start with --ros-args --params-file "
     "config/controller.yaml"),
    ("dualarm_sim.simulator_node", [CONTROLLER],
     "simulator: no description.* parameters: start with --ros-args --params-file "
     "config/dualarm.yaml"),
    ("dualarm_controller.controller_node", list(ROBOT_FILES),
     "controller: no scenario.* parameters: start with --ros-args --params-file "
     "config/study_paper.yaml"),
    ("dualarm_controller.controller_node", [DESCRIPTION, SCENARIO],
     "controller: no rate_hz parameter: start with --ros-args --params-file "
     "config/controller.yaml"),
    ("dualarm_sim.scenario_node", [SCENARIO],
     "scenario: no description.* parameters: start with --ros-args --params-file "
     "config/dualarm.yaml"),
    ("dualarm_sim.scenario_node", [DESCRIPTION],
     "scenario: no scenario.* parameters: start with --ros-args --params-file "
     "config/study_paper.yaml"),
], ids=["sim-rate", "sim-description", "ctl-scenario", "ctl-rate", "scn-description",
        "scn-scenario"])
def test_a_node_without_its_tree_exits_2_naming_it(tmp_path, domain_id, module, files, line):
    env = {"ROS_DOMAIN_ID": str(domain_id), "PATH": "/usr/bin:/bin",
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOG_DIR": str(tmp_path)}
    result = subprocess.run([sys.executable, "-m", module, *params_file_args(*files)],
                            capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 2, result.stderr
    assert result.stderr.splitlines() == [f"error: {line}"], result.stderr


def test_the_controller_without_gains_exits_2_naming_them(ros_domain):
    with pytest.raises(NodeConfigError, match=r"controller: no gains\.\* parameters: start "
                                              r"with --ros-args --params-file "
                                              r"config/controller\.yaml"):
        ControllerNode(cli_args=params_file_args(DESCRIPTION, SCENARIO),
                       parameter_overrides=[Parameter("rate_hz", value=100.0)])


#: Trees the shipped files leave to the schemas' defaults, given here to change them.
SCHEMA_TREES = {"controller": {"ros__parameters": {"direction": {"min_gain": 0.3},
                                                   "reentry": {"min_blend_s": 0.3},
                                                   "nussbaum_zeta_limit": 25.0}}}


@pytest.mark.parametrize("node_class, name, value", [
    (SimulatorNode, "description.arm2.plant_mass_scale", 2.0),
    (SimulatorNode, "scenario.duration_s", 5.0),
    (ControllerNode, "gains.tuned.omega0_rad_s", 10.0),
    (ControllerNode, "direction.min_gain", 0.5),
    (ControllerNode, "reentry.min_blend_s", 0.5),
    (ControllerNode, "nussbaum_zeta_limit", 20.0),
    (ScenarioNode, "scenario.phases.p1_nominal.t_end_s", 5.0),
    (ScenarioNode, "description.arm_names", ["a", "b"]),
], ids=lambda v: v if isinstance(v, str) else None)
def test_a_tree_parameter_set_at_run_time_is_refused_and_nothing_changes(
        executor, spin_nodes, tmp_path, node_class, name, value):
    schema_trees = tmp_path / "schema_trees.yaml"
    schema_trees.write_text(yaml.safe_dump(SCHEMA_TREES))
    node = node_class(cli_args=params_file_args(*STUDY_FILES, schema_trees))
    before = node.get_parameter(name).value
    probe = Node("tree_probe")
    spin_nodes(node, probe)
    client = AsyncParameterClient(probe, node.get_name())
    assert spin_until(executor, client.services_are_ready, WAIT_S)
    future = client.set_parameters([Parameter(name, value=value)])
    assert spin_until(executor, future.done, WAIT_S)
    (result,) = future.result().results
    assert not result.successful
    assert result.reason == f"{name}: {READ_AT_START}"
    assert node.get_parameter(name).value == before


def test_a_sweep_case_file_starts_the_scenario_node(ros_domain, tmp_path):
    """`dualarm sweep --case K` writes a parameter file rcl takes, also for a case without
    direction faults (an empty mapping is no parameter)."""
    config = load_sweep_config()
    cases = draw_cases(12, 7, config)
    case = next(c for c in cases if c.kind == "none")
    path = write_case_scenario(case, config, tmp_path / "case.yaml", 7)
    node = ScenarioNode(cli_args=params_file_args(DESCRIPTION, path))
    try:
        assert node.timeline.duration_s == config.duration_s
        assert len(node.timeline.phases) == len(case_parameters(case, config)["phases"])
    finally:
        node.destroy_node()
