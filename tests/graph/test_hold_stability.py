"""The simulator node refuses hold gains its control rate cannot keep stable: at start-up
(exit 2, one line) and when a parameter change would make them so."""

from __future__ import annotations

import subprocess
import sys

import pytest
from rclpy.parameter import Parameter

from dualarm_msgs_util.node_main import NodeConfigError
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import overrides, params_file_args

from ..conftest import ROBOT_FILES


@pytest.mark.parametrize("extra", [["-p", "mode:=realtime"], []], ids=["realtime", "lockstep"])
def test_a_rate_too_low_for_the_hold_stops_the_node_with_one_line(tmp_path, domain_id, extra):
    env = {"ROS_DOMAIN_ID": str(domain_id), "PATH": "/usr/bin:/bin",
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOG_DIR": str(tmp_path)}
    result = subprocess.run([sys.executable, "-m", "dualarm_sim.simulator_node",
                             *params_file_args(*ROBOT_FILES), "-p", "rate_hz:=10.0", *extra],
                            capture_output=True, text=True, timeout=120, env=env)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = [ln for ln in result.stderr.splitlines() if "hold_kp_nm_rad" in ln]
    assert len(lines) == 1, result.stderr
    for needle in ("hold_kd_nm_s_rad", "rate_hz = 10", "spectral radius"):
        assert needle in lines[0], lines[0]


def test_a_stable_hold_or_another_policy_starts_at_a_low_rate(ros_domain):
    # 10 Hz with gains scaled for it (Kp T = 0.4 < 2 Kd = 2, Kd T = 0.1 < 2 m = 0.22) ...
    files = params_file_args(*ROBOT_FILES)
    node = SimulatorNode(cli_args=files, parameter_overrides=overrides(
        {"rate_hz": 10.0, "hold_kp_nm_rad": 4.0, "hold_kd_nm_s_rad": 1.0}))
    node.destroy_node()
    # ... and brake ignores the hold gains, but needs a damping the rate keeps stable:
    # D T < 2 m (1 N*m*s/rad: 0.1 < 0.22; the default 5 N*m*s/rad gives 0.5, unstable).
    SimulatorNode(cli_args=files, parameter_overrides=overrides(
        {"rate_hz": 10.0, "safe_action": "brake", "safe_damping_nm_s_rad": 1.0})).destroy_node()
    with pytest.raises(NodeConfigError, match="brake .* unstable"):
        SimulatorNode(cli_args=files, parameter_overrides=overrides(
            {"rate_hz": 10.0, "safe_action": "brake"}))
    with pytest.raises(NodeConfigError, match="rate_hz = 10"):
        SimulatorNode(cli_args=files, parameter_overrides=overrides({"rate_hz": 10.0}))


def test_a_change_that_would_make_the_hold_unstable_is_refused(ros_domain):
    sim = SimulatorNode(cli_args=params_file_args(*ROBOT_FILES))  # 100 Hz, defaults: stable
    try:
        def refused(*params: Parameter) -> str:
            result = sim.set_parameters_atomically(list(params))
            assert not result.successful
            return result.reason

        # Kp T = 25 > 2 Kd = 20; Kd T = 0.3 > 2 m = 0.22
        assert "hold_kp_nm_rad = 2500" in refused(Parameter("hold_kp_nm_rad", value=2500.0))
        assert "spectral radius" in refused(Parameter("hold_kd_nm_s_rad", value=30.0))
        assert sim.core.safe.settings.hold_kp_nm_rad == 400.0
        # Both together are stable (Kp T = 25 < 2 Kd = 30, Kd T = 0.15 < 0.22).
        assert sim.set_parameters_atomically([Parameter("hold_kp_nm_rad", value=2500.0),
                                              Parameter("hold_kd_nm_s_rad", value=15.0)]
                                             ).successful
        assert sim.core.safe.settings.hold_kp_nm_rad == 2500.0
        # Under brake the hold gains are not in force; going back to hold checks them.
        assert sim.set_parameters_atomically([Parameter("safe_action", value="brake")]
                                             ).successful
        assert sim.set_parameters_atomically([Parameter("hold_kd_nm_s_rad", value=5.0)]
                                             ).successful
        assert "rate_hz = 100" in refused(Parameter("safe_action", value="hold"))
        assert sim.core.safe.settings.safe_action == "brake"
    finally:
        sim.destroy_node()
