"""A node's start-up: bad input exits 2 with one line, a bug exits 1 with its traceback.

run_node reported every ValueError and OSError of a node's construction in one line with
status 2, as if the parameter files were wrong: a numpy error (np.linalg.LinAlgError is a
ValueError) in the simulator's hold-stability bound read "error: Eigenvalues did not
converge", with nothing to say where. rclpy's parameter exceptions are bad input only
where an override (a parameter file, `-p`) broke a descriptor; a default that breaks its
own descriptor is a bug (parameters.declare).
"""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from rclpy.exceptions import InvalidParameterValueException
from rclpy.node import Node
from rclpy.parameter import Parameter

from dualarm_msgs_util.config import ConfigError
from dualarm_msgs_util.node_main import NodeConfigError
from dualarm_msgs_util.parameters import NODE_OPTIONS, declare
from dualarm_study.graph_study import params_file_args

from ..conftest import REPO, STUDY_FILES

#: A node's main with one of its module's functions broken by a bug (an injected numpy
#: error), run as its console script runs it: argv[1] module, argv[2] function.
BROKEN_NODE = """
import importlib
import sys
import numpy as np
module = importlib.import_module(sys.argv.pop(1))
name = sys.argv.pop(1)
def broken(*args, **kwargs):
    raise np.linalg.LinAlgError("Eigenvalues did not converge")
setattr(module, name, broken)
module.main()
"""


def _env(tmp_path, domain_id: int) -> dict[str, str]:
    # A bare environment; rcl's logging needs a directory (else HOME, which is unset here).
    # The tests' own PYTHONPATH, if any, goes along: the node runs the code they test.
    return {"ROS_DOMAIN_ID": str(domain_id), "PATH": "/usr/bin:/bin",
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOG_DIR": str(tmp_path),
            **{k: v for k, v in os.environ.items() if k == "PYTHONPATH"}}


@pytest.mark.parametrize("module, function", [
    ("dualarm_sim.simulator_node", "smallest_joint_inertia_kgm2"),
    ("dualarm_controller.controller_node", "make_law"),
    ("dualarm_sim.scenario_node", "schedule_events"),
], ids=["simulator", "controller", "scenario"])
def test_an_internal_error_at_start_up_exits_1_with_its_traceback(tmp_path, domain_id,
                                                                  module, function):
    result = subprocess.run([sys.executable, "-c", BROKEN_NODE, module, function,
                             *params_file_args(*STUDY_FILES)], cwd=REPO, capture_output=True,
                            text=True, timeout=120, env=_env(tmp_path, domain_id))
    assert result.returncode == 1, result.stderr
    assert "Traceback (most recent call last)" in result.stderr
    assert result.stderr.rstrip().endswith(
        "numpy.linalg.LinAlgError: Eigenvalues did not converge"), result.stderr
    assert not [ln for ln in result.stderr.splitlines() if ln.startswith("error:")]


@pytest.mark.parametrize("override, needle", [
    ("substep_s:=5.0", "simulator: parameter substep_s: Invalid parameter value (5.0)"),
    ("mode:=5", "simulator: parameter mode: Trying to set parameter 'mode' to '5'"),
], ids=["range", "type"])
def test_an_override_that_breaks_a_descriptor_is_one_line_naming_it(tmp_path, domain_id,
                                                                   override, needle):
    result = subprocess.run([sys.executable, "-m", "dualarm_sim.simulator_node",
                             *params_file_args(*STUDY_FILES), "-p", override], cwd=REPO,
                            capture_output=True, text=True, timeout=120,
                            env=_env(tmp_path, domain_id))
    assert result.returncode == 2, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"error: {needle}"), result.stderr


def test_declare_tells_a_bad_override_from_a_bad_default(ros_domain):
    node = Node("declare_check", parameter_overrides=[Parameter("given", value=5.0),
                                                      Parameter("typed", value="five")],
                **NODE_OPTIONS)
    try:
        with pytest.raises(NodeConfigError, match="declare_check: parameter given: ") as bad:
            declare(node, "given", 0.5, "an override out of range", low=0.0, high=1.0)
        assert isinstance(bad.value, ConfigError)
        with pytest.raises(NodeConfigError, match="declare_check: parameter typed: "):
            declare(node, "typed", 0.5, "an override of another type")
        # No override: our own default breaks our own descriptor, a bug.
        with pytest.raises(InvalidParameterValueException):
            declare(node, "ours", 5.0, "a default out of its range", low=0.0, high=1.0)
    finally:
        node.destroy_node()
