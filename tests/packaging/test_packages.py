"""The four ament_python packages install where colcon/ament and pip expect things.

Builds each package from a copy of its folder (symlinks dereferenced, as an sdist
would), as a wheel and with the `setup.py install` colcon runs, and checks entry points,
the scripts dir from setup.cfg, and the data files (launch, urdf, config, package.xml,
the ament resource marker). Also: every setup.py's install_requires and package.xml name
exactly what the package imports (plus the pip-only data it reads), share_root() lookup
order, and that the launch files start only executables the packages declare.
test_colcon_build.py builds the workspace with colcon and runs a node from the install.
"""

from __future__ import annotations

import ast
import configparser
import importlib.metadata
import os
import re
import shutil
import subprocess
import sys
import types
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pytest

from dualarm_msgs_util import config as da_config

from .layout import (
    LAUNCH_PKG,
    MAY_IMPORT,
    PACKAGES,
    REPO,
    SHARE_PKG,
    SRC,
    console_scripts,
    setup_tree,
    share_files,
)

LAUNCH_DIR = SRC / LAUNCH_PKG / "launch"
REQUIREMENTS = REPO / "requirements.txt"
#: What a third-party import needs: (pip distribution for install_requires, rosdep key
#: for package.xml). None: no such thing. ROS packages (rclpy, *_msgs, *_interfaces and
#: ours) are both, under their own name; any other import must be listed here.
THIRD_PARTY: dict[str, tuple[str | None, str | None]] = {
    "numpy": ("numpy", "python3-numpy"),
    "yaml": ("PyYAML", "python3-yaml"),
    "matplotlib": ("matplotlib", "python3-matplotlib"),  # the report's figures only
    "pinocchio": ("pin", None),  # pip-only: Pinocchio 4 from PyPI, no rosdep key
    "rosbags": ("rosbags", None),  # pip-only
    "distributed": ("distributed", None),  # pip-only: Dask, for `dualarm sweep --cluster`
    # An optional import (share_root() falls back without it); on PyPI it is the wheel
    # ros-ament-index-python, in a Jazzy install ament_index_python: no pip requirement.
    "ament_index_python": (None, "ament_index_python"),
    # launch files only: `ros2 launch` is a ROS install's tool, not a pip dependency.
    "launch": (None, "launch"),
    "launch_ros": (None, "launch_ros"),
}
#: Distributions a package reads without importing them (install_requires only).
#: (example-robot-data: the UR5 URDFs, found through importlib.metadata.)
DATA_REQUIRES = {"dualarm_description": {"example-robot-data"}}
#: Modules that import message packages by name (topics.message_class): the
#: `pkg/msg/Type` strings in them count as imports of `pkg`.
DYNAMIC_MSG_IMPORTS = {"dualarm_msgs_util": ["dualarm_msgs_util/topics.py"]}
MSG_TYPE = re.compile(r"^([a-z][a-z0-9_]*)/msg/[A-Z][A-Za-z0-9]*$")
PIP_ONLY = {"pin", "example-robot-data", "rosbags", "distributed"}
#: Parameters each node takes one by one from a launch file (the node modules declare
#: them); their trees and rate_hz come in parameter files.
NODE_PARAMS = {
    "simulator": {"mode"},
    "controller": {"law", "use_sim_time"},
    "scenario": {"use_sim_time"},
    "recorder": set(),  # takes options (--out, --storage, ...), checked against argparse
}


def copy_package(pkg: str, dest: Path) -> Path:
    """The package folder as an sdist/colcon sees it: symlinks followed, no build junk."""
    target = dest / pkg
    shutil.copytree(SRC / pkg, target, symlinks=False,
                    ignore=shutil.ignore_patterns("*.egg-info", "build", "__pycache__"))
    return target


def run(cmd: list[str], cwd: Path) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_wheel_has_entry_points_and_data_files(pkg: str, tmp_path: Path) -> None:
    src = copy_package(pkg, tmp_path)
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         str(src), "-w", str(tmp_path / "dist")], tmp_path)
    (wheel,) = (tmp_path / "dist").glob(f"{pkg}-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        eps = configparser.ConfigParser()
        for ep_name in (n for n in names if n.endswith(".dist-info/entry_points.txt")):
            eps.read_string(zf.read(ep_name).decode())
    data = {n.split(".data/data/share/", 1)[1] for n in names if ".data/data/share/" in n}
    assert share_files(pkg) <= data
    scripts = dict(eps["console_scripts"]) if eps.has_section("console_scripts") else {}
    assert scripts == console_scripts(pkg)
    assert any(n.startswith(f"{pkg}/") and n.endswith("__init__.py") for n in names)


@pytest.mark.parametrize("pkg", PACKAGES)
def test_colcon_style_install_layout(pkg: str, tmp_path: Path) -> None:
    """What colcon's ament_python build runs: scripts in lib/<pkg> (setup.cfg), share/."""
    cfg = configparser.ConfigParser()
    cfg.read(SRC / pkg / "setup.cfg")
    assert cfg["develop"]["script_dir"] == f"$base/lib/{pkg}"
    assert cfg["install"]["install_scripts"] == f"$base/lib/{pkg}"
    src = copy_package(pkg, tmp_path)
    prefix, build = tmp_path / "install", tmp_path / "build"
    build.mkdir()
    run([sys.executable, "setup.py", "-q", "egg_info", "--egg-base", str(build),
         "build", "--build-base", str(build / "b"), "install", "--prefix", str(prefix),
         "--record", str(tmp_path / "record.txt"), "--single-version-externally-managed"], src)
    for script in console_scripts(pkg):
        assert (prefix / "lib" / pkg / script).is_file(), script
    installed = {str(p.relative_to(prefix / "share")) for p in (prefix / "share").rglob("*")
                 if p.is_file()}
    assert share_files(pkg) <= installed
    assert list((prefix / "lib").glob(f"python3*/site-packages/{pkg}/__init__.py"))


def test_editable_build_works_from_the_source_folder(tmp_path: Path) -> None:
    """`make` installs with `pip install -e` (PEP 660; built here from a copy so the source
    tree stays untouched). setuptools' editable wheels carry no data_files: there
    share_root() finds the source checkout instead, which test_share_root_* covers."""
    src = copy_package(LAUNCH_PKG, tmp_path)
    code = ("import sys; from setuptools import build_meta as b; "
            "print(b.build_editable(sys.argv[1]))")
    run([sys.executable, "-c", code, str(tmp_path / "ed")], src)
    (wheel,) = (tmp_path / "ed").glob("*.whl")
    with zipfile.ZipFile(wheel) as zf:
        eps = next(n for n in zf.namelist() if n.endswith(".dist-info/entry_points.txt"))
        assert "simulator = dualarm_sim.simulator_node:main" in zf.read(eps).decode()


def test_share_folders_are_links_to_the_repository_folders() -> None:
    for folder in ("urdf", "config"):
        link = SRC / SHARE_PKG / folder
        assert link.is_symlink() and os.readlink(link) == f"../../../{folder}"
        assert link.resolve() == (REPO / folder).resolve()


def test_setup_py_avoids_options_current_setuptools_rejects() -> None:
    for pkg in PACKAGES:
        keywords = {k.arg for n in ast.walk(setup_tree(pkg)) if isinstance(n, ast.Call)
                    for k in n.keywords}
        assert not keywords & {"tests_require", "setup_requires", "use_2to3"}, pkg


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_is_rosdep_clean(pkg: str) -> None:
    root = ET.parse(SRC / pkg / "package.xml").getroot()
    assert root.get("format") == "3" and root.findtext("name") == pkg
    assert root.findtext("export/build_type") == "ament_python"
    setup_kw = setup_keywords(pkg)
    assert root.findtext("version") == setup_kw["version"]
    assert root.findtext("description") == setup_kw["description"]
    assert root.findtext("license") == setup_kw["license"]
    deps = {e.text for e in root if e.tag.endswith("depend")}
    assert not deps & PIP_ONLY, "pip-only packages have no rosdep key"


# ------------------------------------------------------------------ dependencies


def setup_keywords(pkg: str) -> dict[str, object]:
    """The setup(...) keywords of setup.py that are literals (PACKAGE resolved)."""
    tree = setup_tree(pkg)
    names = {t.id: n.value.value for n in tree.body if isinstance(n, ast.Assign)
             for t in n.targets if isinstance(t, ast.Name) and isinstance(n.value, ast.Constant)}
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, "id", "") == "setup")
    out: dict[str, object] = {}
    for kw in call.keywords:
        if isinstance(kw.value, ast.Name) and kw.value.id in names:
            out[str(kw.arg)] = names[kw.value.id]
        else:
            try:
                out[str(kw.arg)] = ast.literal_eval(kw.value)
            except ValueError:
                continue  # computed (data_files, packages)
    return out


def imported_modules(pkg: str) -> set[str]:
    """Top-level modules the package's code and launch files import (anywhere, also
    inside functions), without the standard library and the package itself."""
    files = [*(SRC / pkg / pkg).rglob("*.py"), *(SRC / pkg).glob("launch/*.py")]
    names: set[str] = set()
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    for rel in DYNAMIC_MSG_IMPORTS.get(pkg, []):
        for node in ast.walk(ast.parse((SRC / pkg / rel).read_text())):
            if isinstance(node, ast.Constant) and isinstance(node.value, str):
                if match := MSG_TYPE.match(node.value):
                    names.add(match.group(1))
    return names - set(sys.stdlib_module_names) - {pkg}


def is_ros_package(module: str) -> bool:
    return (module == "rclpy" or module in PACKAGES
            or module.endswith(("_msgs", "_interfaces")))


def dependency_names(module: str) -> tuple[str | None, str | None]:
    """(pip distribution, rosdep key) for an imported module."""
    if is_ros_package(module):
        return module, module
    assert module in THIRD_PARTY, (
        f"new import {module!r}: add it to THIRD_PARTY with its pip and rosdep names")
    return THIRD_PARTY[module]


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def install_requires(pkg: str) -> list[str]:
    value = setup_keywords(pkg)["install_requires"]
    assert isinstance(value, list)
    return value


def pinned_requirements() -> set[str]:
    """Canonical names of the distributions requirements.txt pins (extras dropped)."""
    out = set()
    for line in REQUIREMENTS.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            assert "==" in line, f"requirements.txt pins every line: {line!r}"
            out.add(canonical(re.split(r"[\[=<>~!]", line, maxsplit=1)[0]))
    return out


@pytest.mark.parametrize("pkg", PACKAGES)
def test_install_requires_names_what_the_package_imports(pkg: str) -> None:
    wanted = {pip for pip, _ in map(dependency_names, imported_modules(pkg)) if pip}
    wanted |= DATA_REQUIRES.get(pkg, set())
    declared = install_requires(pkg)
    assert all(re.fullmatch(r"[A-Za-z0-9_.-]+", r) for r in declared), (
        "no versions in setup.py: they are pinned once, in requirements.txt")
    assert sorted(map(canonical, declared)) == sorted(map(canonical, wanted)), pkg


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_xml_names_what_the_package_imports(pkg: str) -> None:
    root = ET.parse(SRC / pkg / "package.xml").getroot()
    exec_deps = [e.text for e in root.findall("exec_depend")]
    assert len(exec_deps) == len(set(exec_deps)), "an exec_depend is listed twice"
    wanted = {key for _, key in map(dependency_names, imported_modules(pkg)) if key}
    assert sorted(exec_deps) == sorted(wanted), pkg
    assert not root.findall("depend") and not root.findall("build_depend"), (
        "pure Python packages: exec_depend (and test_depend) only")
    assert {e.text for e in root.findall("test_depend")} == {"python3-pytest"}


@pytest.mark.parametrize("pkg", PACKAGES)
def test_package_imports_only_the_layers_below_it(pkg: str) -> None:
    """No package reaches up or sideways: the controller never imports the simulator nor
    the simulator the controller (both build on the description and the message
    plumbing), and neither the studies, so each builds, installs and is tested without
    those above it."""
    ours = imported_modules(pkg) & set(PACKAGES)
    assert ours <= MAY_IMPORT[pkg], f"{pkg} imports {sorted(ours - MAY_IMPORT[pkg])}"


@pytest.mark.parametrize("pkg", PACKAGES)
def test_install_requires_are_installed_and_pinned(pkg: str) -> None:
    """Each name is a distribution this environment really has (so the spelling is what
    pip and a Jazzy install call it), and requirements.txt pins it: PyPI's ROS 2 wheels
    as ros-jazzy-<name> (they install a <name> distribution too)."""
    pinned = pinned_requirements()
    for req in install_requires(pkg):
        importlib.metadata.distribution(req)  # PackageNotFoundError: misspelt or missing
        if req not in PACKAGES:
            assert {canonical(req), f"ros-jazzy-{canonical(req)}"} & pinned, req


# ------------------------------------------------------------------ share_root() order


def test_share_root_env_then_source_checkout(monkeypatch: pytest.MonkeyPatch,
                                             tmp_path: Path) -> None:
    # The venv has ament_index_python (PyPI's ROS 2 wheels) but no sourced install: its
    # lookups then raise OSError ("AMENT_PREFIX_PATH is not set"), which must not matter.
    monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    monkeypatch.setenv("DUALARM_SHARE", str(tmp_path))
    assert da_config.share_root() == tmp_path
    monkeypatch.delenv("DUALARM_SHARE")
    assert da_config.share_root() == REPO


def _fake_share(root: Path) -> Path:
    (root / "config").mkdir(parents=True)
    (root / "urdf").mkdir()
    (root / "config" / "dualarm.yaml").write_text("{}\n")
    return root


def test_share_root_installed_ament_index_then_pip_data(monkeypatch: pytest.MonkeyPatch,
                                                        tmp_path: Path) -> None:
    monkeypatch.delenv("DUALARM_SHARE", raising=False)
    # A sourced ROS install without dualarm_sim: the ament index has no such package.
    (tmp_path / "empty_prefix").mkdir()
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "empty_prefix"))
    outside = tmp_path / "site-packages" / "dualarm_msgs_util" / "config.py"
    monkeypatch.setattr(da_config, "__file__", str(outside))  # not in a checkout
    pip_prefix = tmp_path / "venv"
    _fake_share(pip_prefix / "share" / SHARE_PKG)
    monkeypatch.setattr(da_config.sysconfig, "get_path", lambda name: str(pip_prefix))
    assert da_config.share_root() == pip_prefix / "share" / SHARE_PKG

    ament = _fake_share(tmp_path / "install" / "share" / SHARE_PKG)
    fake = types.ModuleType("ament_index_python.packages")
    fake.get_package_share_directory = lambda name: str(ament)  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, "ament_index_python", types.ModuleType("ament_index_python"))
    monkeypatch.setitem(sys.modules, "ament_index_python.packages", fake)
    assert da_config.share_root() == ament


# ------------------------------------------------------------------ launch files


def launch_nodes(path: Path) -> list[dict[str, object]]:
    """The keyword arguments (constants, plus parameter names) of every Node(...) call."""
    out = []
    for call in ast.walk(ast.parse(path.read_text())):
        if isinstance(call, ast.Call) and getattr(call.func, "id", "") == "Node":
            kw = {k.arg: k.value for k in call.keywords}
            entry: dict[str, object] = {
                k: v.value for k, v in kw.items() if isinstance(v, ast.Constant)}
            params: set[str] = set()
            if isinstance(kw.get("parameters"), ast.List):
                for d in kw["parameters"].elts:  # type: ignore[attr-defined]
                    params |= {k.value for k in getattr(d, "keys", []) if k is not None}
            entry["params"] = params
            entry["flags"] = {a.value for a in getattr(kw.get("arguments"), "elts", [])
                              if isinstance(a, ast.Constant) and str(a.value).startswith("--")}
            out.append(entry)
    return out


def cli_flags(entry_point: str) -> set[str]:
    """The --options a console script's module declares with argparse add_argument, there
    or in the modules of its package it imports from (the recorder's options live in
    bag_options.py, shared with `dualarm record`)."""
    module = entry_point.split(":")[0].split(".")
    path = SRC / module[0] / Path(*module).with_suffix(".py")
    tree = ast.parse(path.read_text())
    trees = [tree] + [ast.parse((path.parent / f"{node.module}.py").read_text())
                      for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                      and node.level == 1 and node.module
                      and (path.parent / f"{node.module}.py").is_file()]
    return {a.value for t in trees for call in ast.walk(t)
            if isinstance(call, ast.Call) and getattr(call.func, "attr", "") == "add_argument"
            for a in call.args if isinstance(a, ast.Constant) and str(a.value).startswith("--")}


def test_launch_files_compile_and_use_declared_executables() -> None:
    files = sorted(LAUNCH_DIR.glob("*.launch.py"))
    assert [f.name for f in files][:1] and (LAUNCH_DIR / "study.launch.py") in files
    for path in files:
        compile(path.read_text(), str(path), "exec")
        nodes = launch_nodes(path)
        assert nodes, path
        for node in nodes:
            pkg, exe = node["package"], node["executable"]
            assert pkg in PACKAGES and exe in console_scripts(str(pkg)), (path.name, pkg, exe)
            name = str(node.get("name", exe))
            assert node["params"] <= NODE_PARAMS[name], (path.name, name, node["params"])
            assert node["flags"] <= cli_flags(console_scripts(str(pkg))[str(exe)]), node
    study = {n["name"] for n in launch_nodes(LAUNCH_DIR / "study.launch.py")}
    assert study == set(NODE_PARAMS)
