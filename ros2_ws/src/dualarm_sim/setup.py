"""ament_python package dualarm_sim; also installs with plain `pip install -e`."""

from setuptools import find_packages, setup

PACKAGE = "dualarm_sim"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    # Versions are pinned once, in the repository's requirements.txt.
    install_requires=["dualarm_msgs_util", "numpy", "PyYAML", "pin"],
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
