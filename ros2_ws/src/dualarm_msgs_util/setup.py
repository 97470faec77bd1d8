"""ament_python package dualarm_msgs_util; also installs with plain `pip install -e`."""

from setuptools import find_packages, setup

PACKAGE = "dualarm_msgs_util"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    # The Fast DDS participant profile dds.py hands every process (the short lease).
    package_data={PACKAGE: ["fastdds_participant.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    # What the package imports, by distribution name; versions are pinned once, in the
    # repository's requirements.txt (PyPI's ROS 2 wheels there: ros-jazzy-<name>).
    # ament_index_python is optional (share lookup) and named in package.xml only.
    install_requires=[
        "rclpy", "rcl_interfaces", "rosgraph_msgs", "sensor_msgs", "std_msgs",
        "rosbags", "numpy", "PyYAML",
    ],
    zip_safe=True,
    description=(
        "Topic contract, message/numpy conversion, rclpy node plumbing and "
        "bag record/replay for dualarm."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder = dualarm_msgs_util.recorder_node:main",
            "replayer = dualarm_msgs_util.replayer_node:main",
        ],
    },
)
