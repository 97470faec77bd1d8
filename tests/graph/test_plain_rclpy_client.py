"""The graph is an ordinary ROS 2 graph: a plain rclpy client, with no dualarm import,
finds its nodes, reads its topics and sets a fault through /scenario's parameters."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CLIENT = Path(__file__).with_name("plain_rclpy_client.py")
JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]


def test_plain_rclpy_client_sees_reads_and_sets_faults(domain_id: int) -> None:
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain_id)}
    dualarm = Path(sys.executable).with_name("dualarm")
    up = subprocess.Popen([str(dualarm), "up", "--mode", "realtime"], cwd=REPO, env=env,
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        client = subprocess.run([sys.executable, str(CLIENT)], cwd="/", env=env,
                                capture_output=True, text=True, timeout=120)
    finally:
        up.send_signal(signal.SIGINT)
        _, up_log = up.communicate(timeout=30)
    assert client.returncode == 0, f"{client.stderr}\n--- dualarm up:\n{up_log[-3000:]}"
    seen = json.loads(client.stdout.strip().splitlines()[-1])
    assert {"/simulator", "/controller", "/scenario"} <= set(seen["nodes"])
    assert sorted(seen["joint_state_names"]) == sorted(JOINTS)
    params = set(seen["scenario_parameters"])
    assert {f"direction.{j}" for j in JOINTS} <= params
    assert {"wrench.arm2.force_n", "mass_scale.arm2",
            "friction.arm1_joint1.viscous_nm_s_rad"} <= params
    assert seen["set_reversed"]["successful"], seen["set_reversed"]
    assert seen["truth_gain_seen"] == -1.0
    assert not seen["set_nan"]["successful"]
    assert "direction.arm1_joint1" in seen["set_nan"]["reason"]
    assert "out of range" in seen["set_nan"]["reason"]  # rclpy's check of the range
    assert "value: nan" in seen["set_nan"]["reason"]
