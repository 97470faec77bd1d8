"""ament_python package dualarm_controller; also installs with plain `pip install -e`."""

from setuptools import find_packages, setup

PACKAGE = "dualarm_controller"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    # What the package imports, by distribution name; versions are pinned once, in the
    # repository's requirements.txt (PyPI's ROS 2 wheels there: ros-jazzy-<name>).
    install_requires=[
        "dualarm_msgs_util", "dualarm_description", "rclpy", "rcl_interfaces", "sensor_msgs",
        "std_msgs", "numpy", "pin",
    ],
    zip_safe=True,
    description=(
        "Synchronous sliding-mode control laws (proposed, SSMC, CTC) and the controller node."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "controller = dualarm_controller.controller_node:main",
        ],
    },
)
