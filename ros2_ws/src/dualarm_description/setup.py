"""ament_python package dualarm_description; also installs with plain `pip install -e`."""

import os

from setuptools import find_packages, setup

PACKAGE = "dualarm_description"


def share_tree(folder: str) -> list[tuple[str, list[str]]]:
    """data_files entries installing `folder` (subfolders kept) under share/<pkg>/.

    `urdf` and `config` here are symlinks to the repository-level folders, so colcon
    (which builds from this folder), `pip wheel` and `pip install -e` all see them.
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
        *share_tree("urdf"),
        *share_tree("config"),
    ],
    # What the package imports, by distribution name (plus example-robot-data, whose
    # UR5 URDFs config/dualarm_ur5.yaml names); versions are pinned once, in the
    # repository's requirements.txt.
    install_requires=["dualarm_msgs_util", "numpy", "pin", "example-robot-data"],
    zip_safe=True,
    description=("The dual-arm robot both sides know: description, Pinocchio model, "
                 "drive datasheet, reference trajectory; URDFs and configuration."),
    license="Apache-2.0",
)
