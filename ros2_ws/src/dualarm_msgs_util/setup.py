"""ament_python package dualarm_msgs_util; also installs with plain `pip install -e`."""

from setuptools import find_packages, setup

PACKAGE = "dualarm_msgs_util"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
    ],
    # Versions are pinned once, in the repository's requirements.txt.
    install_requires=["numpy", "PyYAML"],
    zip_safe=True,
    description=(
        "Message/numpy conversion, the two-backend middleware runtime, "
        "bag record/replay and analysis for dualarm."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "recorder = dualarm_msgs_util.recorder_node:main",
            "replayer = dualarm_msgs_util.replayer_node:main",
        ],
    },
)
