"""ament_python package dualarm_sim; also installs with plain `pip install -e`."""

import os

from setuptools import find_packages, setup

PACKAGE = "dualarm_sim"


def share_tree(folder: str) -> list[tuple[str, list[str]]]:
    """data_files entries installing `folder` (subfolders kept) under share/<pkg>/.

    The launch files; the URDFs and configuration are dualarm_description's share.
    """
    entries = []
    for root, _dirs, files in sorted(os.walk(folder, followlinks=True)):
        paths = sorted(os.path.join(root, f) for f in files if not f.endswith((".pyc", "~")))
        if paths and "__pycache__" not in root.split(os.sep):
            entries.append((os.path.join("share", PACKAGE, root), paths))
    return entries


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *share_tree("launch"),
    ],
    # What the package imports, by distribution name; versions are pinned once, in the
    # repository's requirements.txt (PyPI's ROS 2 wheels there: ros-jazzy-<name>).
    install_requires=[
        "dualarm_msgs_util", "dualarm_description", "rclpy", "rcl_interfaces",
        "rosgraph_msgs", "sensor_msgs", "std_msgs", "numpy", "pin",
    ],
    zip_safe=True,
    description="Pinocchio dual-arm plant, simulator and scenario nodes.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "simulator = dualarm_sim.simulator_node:main",
            "scenario = dualarm_sim.scenario_node:main",
        ],
    },
)
