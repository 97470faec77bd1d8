"""The controller deploys without the simulator (#19): in a fresh venv holding only the
lower packages (dualarm_msgs_util, dualarm_description) and dualarm_controller, the
controller node starts from its parameter files and answers a plain rclpy JointState
publisher on both command topics, and `import dualarm_sim` fails there.

The venv gets its third-party packages (rclpy's wheels, Pinocchio, numpy) from the
project's venv through a path file, so the test installs nothing from a registry; of
ours it holds exactly the three packages, installed by pip from their folders.
"""

from __future__ import annotations

import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from dualarm_msgs_util import topics
from dualarm_msgs_util.joint_io import arrays_to_joint_state
from dualarm_msgs_util.node_main import spin_until

from ..conftest import STUDY_FILES
from .layout import SRC

DEPLOYED = ("dualarm_msgs_util", "dualarm_description", "dualarm_controller")
#: Files of the project's site-packages that set up its third-party packages when Python
#: starts (Pinocchio's cmeel prefix, the ROS wheels' library paths).
BOOTSTRAP_PTH = ("cmeel.pth", "ros_wheels_bootstrapper.pth")
JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]


def _controller_venv(folder: Path) -> Path:
    """A venv with the three packages installed and the project's third-party ones."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True)
    python = folder / "bin" / "python"
    target = Path(subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        check=True, capture_output=True, text=True).stdout.strip())
    ours = Path(next(p for p in site.getsitepackages() if Path(p).is_dir()))
    (target / "00_project_site_packages.pth").write_text(f"{ours}\n")
    for name in BOOTSTRAP_PTH:
        if (ours / name).exists():
            shutil.copy(ours / name, target / name)
    # Built from copies (symlinks followed, as an sdist would): the build leaves the
    # source folders as they are.
    copies = [shutil.copytree(SRC / p, folder.parent / "src" / p, ignore=shutil.ignore_patterns(
        "*.egg-info", "build", "__pycache__")) for p in DEPLOYED]
    subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q",
                    "--no-deps", "--no-build-isolation", *map(str, copies)],
                   check=True, capture_output=True, text=True, timeout=300)
    return python


class PlainClient(Node):
    """What a robot's state publisher and a ros2_control listener would be: plain rclpy."""

    def __init__(self) -> None:
        super().__init__("plain_client")
        self.states = self.create_publisher(JointState, topics.JOINT_STATES.name,
                                            topics.JOINT_STATES.qos)
        self.named: list[JointState] = []
        self.arrays: dict[str, list[Float64MultiArray]] = {"arm1": [], "arm2": []}
        self.create_subscription(JointState, topics.EFFORT_COMMANDS.name, self.named.append,
                                 topics.EFFORT_COMMANDS.qos)
        for arm in self.arrays:
            spec = topics.ros2_control_topic(arm)
            self.create_subscription(Float64MultiArray, spec.name,
                                     self.arrays[arm].append, spec.qos)


def test_the_controller_runs_where_the_simulator_is_not_installed(tmp_path, executor,
                                                                  ros_domain) -> None:
    python = _controller_venv(tmp_path / "venv")
    missing = subprocess.run([str(python), "-c", "import dualarm_sim"], capture_output=True,
                             text=True)
    assert missing.returncode != 0 and "No module named 'dualarm_sim'" in missing.stderr
    where = subprocess.run(
        [str(python), "-c", "import dualarm_controller, dualarm_description, dualarm_msgs_util "
         "as m; print(dualarm_controller.__file__, dualarm_description.__file__, m.__file__)"],
        capture_output=True, text=True, check=True, cwd=tmp_path).stdout.split()
    assert all(path.startswith(str(tmp_path / "venv")) for path in where), where
    env = {**os.environ, "ROS_DOMAIN_ID": str(ros_domain), "PYTHONPATH": ""}
    args = [arg for path in STUDY_FILES for arg in ("--params-file", str(path))]
    node = subprocess.Popen([str(python), "-m", "dualarm_controller.controller_node",
                             "--ros-args", *args], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    client = PlainClient()
    executor.add_node(client)
    try:
        q0 = np.deg2rad([90.0, 0.0, 0.0] * 2)
        state = arrays_to_joint_state(JointState, JOINTS, q0, np.zeros(6), None, 0)

        def answered() -> bool:
            if node.poll() is not None:
                return True
            client.states.publish(state)
            return bool(client.named and client.arrays["arm1"] and client.arrays["arm2"])

        assert spin_until(executor, answered, 60.0, poll_s=0.2)
        assert node.poll() is None, node.stdout.read()
        command = client.named[0]
        assert list(command.name) == JOINTS and len(command.effort) == 6
        assert all(len(msg.data) == 3 for arm in client.arrays.values() for msg in arm)
    finally:
        executor.remove_node(client)
        client.destroy_node()
        node.terminate()
        node.wait(30)
