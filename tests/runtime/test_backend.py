"""Backend selection: forced by DUALARM_BACKEND, automatic otherwise."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from dualarm_msgs_util import runtime as rt


def test_choose_backend_rules() -> None:
    def yes() -> bool:
        return True

    def no() -> bool:
        return False

    assert rt.choose_backend({}, no) == "cyclone"
    assert rt.choose_backend({}, yes) == "rclpy"
    assert rt.choose_backend({"DUALARM_BACKEND": "auto"}, yes) == "rclpy"
    assert rt.choose_backend({"DUALARM_BACKEND": "cyclone"}, yes) == "cyclone"
    assert rt.choose_backend({"DUALARM_BACKEND": "rclpy"}, yes) == "rclpy"
    with pytest.raises(rt.BackendError, match="import rclpy"):
        rt.choose_backend({"DUALARM_BACKEND": "rclpy"}, no)
    with pytest.raises(rt.BackendError, match="one of"):
        rt.choose_backend({"DUALARM_BACKEND": "zenoh"}, no)


def test_auto_is_cyclone_here() -> None:
    assert rt.backend_name() == "cyclone"
    assert rt.message_type("sensor_msgs/msg/JointState").__module__ == "sensor_msgs.msg"


def test_forcing_rclpy_without_rclpy_fails_clearly() -> None:
    env = dict(os.environ, DUALARM_BACKEND="rclpy", PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.run(
        [sys.executable, "-c", "from dualarm_msgs_util import runtime as rt; rt.init(args=[])"],
        env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    assert "BackendError" in proc.stderr and "DUALARM_BACKEND=rclpy" in proc.stderr
