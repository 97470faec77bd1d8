"""Where our packages live and what each must install: shared by test_packages.py
and test_colcon_build.py."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SRC = REPO / "ros2_ws" / "src"
#: Our packages, lowest first: messages and node plumbing, the robot both sides know
#: (description, model, datasheet, reference, and the share of URDFs and configuration),
#: the plant and its nodes, the laws and their node, the studies (CLI, sweeps, analysis).
PACKAGES = ["dualarm_msgs_util", "dualarm_description", "dualarm_sim", "dualarm_controller",
            "dualarm_study"]
#: What each package may import of ours: the simulator and the controller build on the
#: same two lower packages and never on each other, so either installs without the other.
MAY_IMPORT = {
    "dualarm_msgs_util": set(),
    "dualarm_description": {"dualarm_msgs_util"},
    "dualarm_sim": {"dualarm_msgs_util", "dualarm_description"},
    "dualarm_controller": {"dualarm_msgs_util", "dualarm_description"},
    "dualarm_study": {"dualarm_msgs_util", "dualarm_description", "dualarm_sim",
                      "dualarm_controller"},
}
#: The package whose share holds urdf/ and config/; LAUNCH_PKG's holds launch/.
SHARE_PKG = "dualarm_description"
LAUNCH_PKG = "dualarm_sim"


def setup_tree(pkg: str) -> ast.Module:
    return ast.parse((SRC / pkg / "setup.py").read_text())


def console_scripts(pkg: str) -> dict[str, str]:
    """name -> module:function from the console_scripts in setup.py (parsed, not run)."""
    for node in ast.walk(setup_tree(pkg)):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=True):
                if isinstance(key, ast.Constant) and key.value == "console_scripts":
                    entries = [e.value for e in value.elts]  # type: ignore[attr-defined]
                    return dict(tuple(p.strip() for p in e.split("=", 1)) for e in entries)
    return {}


def share_files(pkg: str) -> set[str]:
    """Paths below share/ that the package must install."""
    out = {f"ament_index/resource_index/packages/{pkg}", f"{pkg}/package.xml"}
    for folder in {SHARE_PKG: ("urdf", "config"), LAUNCH_PKG: ("launch",)}.get(pkg, ()):
        root = SRC / pkg / folder
        out |= {f"{pkg}/{p.relative_to(SRC / pkg)}" for p in root.rglob("*")
                if p.is_file() and "__pycache__" not in p.parts}
    return out
