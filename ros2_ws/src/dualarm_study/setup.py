"""ament_python package dualarm_study; also installs with plain `pip install -e`."""

from setuptools import find_packages, setup

PACKAGE = "dualarm_study"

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
        "dualarm_msgs_util", "dualarm_description", "dualarm_sim", "dualarm_controller",
        "rclpy", "rcl_interfaces", "rosgraph_msgs", "sensor_msgs", "std_msgs", "numpy", "pin",
        "matplotlib",
        # `dualarm sweep --cluster` only (imported there): Dask's scheduler client.
        "distributed",
    ],
    zip_safe=True,
    description=(
        "Studies (headless and over the node graph), sweeps, analysis and the dualarm "
        "command line."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "dualarm = dualarm_study.cli:main",
        ],
    },
)
