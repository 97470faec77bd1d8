"""What CI needs for `ros2 run`: the workspace builds with colcon, and a node runs from
the install, with the install's own copies of our packages.

colcon (pinned in requirements.txt) builds ros2_ws/src into a temporary build/ and
install/ with the venv's Python, as `make build` does. The install's local_setup.sh
gives the environment `ros2 run` sees (AMENT_PREFIX_PATH, PYTHONPATH); the simulator
is found through ament_index_python like `ros2 run dualarm_sim simulator` finds it
(<prefix>/lib/dualarm_sim/simulator), started on the test's private domain, heard by
a plain rclpy subscriber in this process, and stopped with SIGINT. How long the build
takes is bench/bench_colcon_build.py's to measure, not a test's.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ament_index_python.packages import get_package_prefix, get_package_share_directory
from sensor_msgs.msg import JointState

from .layout import PACKAGES, SHARE_PKG, SRC, console_scripts, share_files

JOINTS = {f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)}
BUILD_TIMEOUT_S = 180
#: Wall time for the simulator's first /joint_states (start-up: Pinocchio model, DDS).
FIRST_STATE_TIMEOUT_S = 30.0
#: After SIGINT, a node still running this long (wall s) hangs: a bound for a loaded
#: machine, not a timing goal.
EXIT_TIMEOUT_S = 30.0


def colcon_command() -> list[str]:
    """colcon from this interpreter's environment: the scripts it installs then run with
    this Python (their shebang), which has rclpy, pin and rosbags."""
    script = Path(sys.executable).with_name("colcon")
    if script.is_file():
        return [str(script)]
    try:  # a venv on a system colcon (ROS_DISTRO=jazzy): run it with this Python
        import colcon_core.command  # noqa: F401
    except ImportError:
        pytest.fail("colcon is not installed: `make venv` installs it (requirements.txt)")
    return [sys.executable, "-c",
            "import sys; from colcon_core.command import main; sys.exit(main())"]


def sourced_environment(install: Path) -> dict[str, str]:
    """os.environ after `. install/local_setup.sh`, as a shell that sourced it has."""
    dump = "import json, os; print(json.dumps(dict(os.environ)))"
    proc = subprocess.run(
        ["sh", "-c", '. "$1" && exec "$2" -c "$3"', "sh",
         str(install / "local_setup.sh"), sys.executable, dump],
        capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, str]]:
    """(install base, the environment after sourcing it): one colcon build per module."""
    root = tmp_path_factory.mktemp("colcon")
    env = dict(os.environ, COLCON_HOME=str(root / "colcon_home"))  # no user defaults
    for stale in ("AMENT_PREFIX_PATH", "COLCON_PREFIX_PATH"):
        # Only a prefix that really exists (a sourced Jazzy) may stay; colcon warns otherwise.
        paths = [p for p in env.get(stale, "").split(os.pathsep) if p and Path(p).is_dir()]
        if paths:
            env[stale] = os.pathsep.join(paths)
        else:
            env.pop(stale, None)
    cmd = [*colcon_command(), "--log-base", str(root / "log"), "build",
           "--base-paths", str(SRC), "--build-base", str(root / "build"),
           "--install-base", str(root / "install"), "--event-handlers", "console_direct-"]
    proc = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True,
                          timeout=BUILD_TIMEOUT_S, check=False)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    install = root / "install"
    return install, sourced_environment(install)


def test_build_installs_every_package_for_ament(colcon_install, monkeypatch) -> None:
    install, env = colcon_install
    monkeypatch.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
    for pkg in PACKAGES:
        prefix = Path(get_package_prefix(pkg))
        assert prefix == install / pkg, (pkg, prefix)  # isolated layout: install/<pkg>
        for script in console_scripts(pkg):  # what `ros2 run <pkg> <script>` executes
            exe = prefix / "lib" / pkg / script
            assert exe.is_file() and os.access(exe, os.X_OK), exe
        share = prefix / "share"
        installed = {str(p.relative_to(share)) for p in share.rglob("*") if p.is_file()}
        assert share_files(pkg) <= installed, pkg
    share = Path(get_package_share_directory(SHARE_PKG))
    assert (share / "config" / "dualarm.yaml").is_file()
    assert not (share / "config").is_symlink(), "an install copies the data, no links back"


def test_install_imports_its_own_packages(colcon_install, tmp_path: Path) -> None:
    """With the install sourced, Python takes our packages (and the share folder) from
    install/<pkg>/lib/python3.*/site-packages, not from the venv's editable installs."""
    install, env = colcon_install
    probe = (
        "import json, importlib, importlib.metadata as md\n"
        f"pkgs = {PACKAGES!r}\n"
        "mods = {p: importlib.import_module(p).__file__ for p in pkgs}\n"
        "dists = {p: str(md.distribution(p).locate_file('')) for p in pkgs}\n"
        "from dualarm_msgs_util.config import share_root\n"
        "print(json.dumps({'modules': mods, 'dists': dists, 'share': str(share_root())}))\n")
    env = {k: v for k, v in env.items() if k != "DUALARM_SHARE"}
    proc = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    found = json.loads(proc.stdout.strip().splitlines()[-1])
    for pkg in PACKAGES:
        (site,) = (install / pkg / "lib").glob("python3*/site-packages")
        assert Path(found["modules"][pkg]) == site / pkg / "__init__.py", found
        assert Path(found["dists"][pkg]) == site, found
    assert Path(found["share"]) == install / SHARE_PKG / "share" / SHARE_PKG


#: `dualarm --help`'s verbs (the CLI contract).
CLI_VERBS = ("study", "up", "fault", "record", "replay", "report", "bag", "sweep")


def test_dualarm_cli_runs_from_the_install(colcon_install, tmp_path: Path) -> None:
    """`ros2 run dualarm_study dualarm`: the CLI lives in dualarm_study (not in the
    controller package), and its installed script lists every verb outside the checkout."""
    install, env = colcon_install
    exe = install / "dualarm_study" / "lib" / "dualarm_study" / "dualarm"
    assert not (install / "dualarm_controller" / "lib" / "dualarm_controller" / "dualarm").exists()
    env = {k: v for k, v in env.items() if k != "DUALARM_SHARE"}
    proc = subprocess.run([str(exe), "--help"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    usage = proc.stdout.splitlines()[0]
    assert usage.startswith("usage: dualarm ") and all(v in usage for v in CLI_VERBS), usage


def test_ros2_run_simulator_publishes_joint_states(colcon_install, domain_id, executor,
                                                   monkeypatch, tmp_path: Path) -> None:
    """`ros2 run dualarm_sim simulator` without a controller (realtime mode keeps
    publishing, the safe torque standing in for commands); SIGINT ends it cleanly."""
    install, env = colcon_install
    monkeypatch.setenv("AMENT_PREFIX_PATH", env["AMENT_PREFIX_PATH"])
    exe = Path(get_package_prefix("dualarm_sim")) / "lib" / "dualarm_sim" / "simulator"
    share = Path(get_package_share_directory(SHARE_PKG)) / "config"
    env = {k: v for k, v in env.items() if k != "DUALARM_SHARE"}
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("ROS_STATIC_PEERS", None)

    import rclpy

    node = rclpy.create_node("colcon_build_probe")
    received: list[JointState] = []
    node.create_subscription(JointState, "/joint_states", received.append, 10)
    executor.add_node(node)

    out, err = tmp_path / "simulator.out", tmp_path / "simulator.err"
    with out.open("w") as fout, err.open("w") as ferr:
        # cwd outside the checkout: the parameter files and the URDFs they name must come
        # from the install's share.
        proc = subprocess.Popen(
            [str(exe), "--ros-args", "--params-file", str(share / "dualarm.yaml"),
             "--params-file", str(share / "controller.yaml"), "-p", "mode:=realtime",
             "-p", "min_state_subscribers:=0"],
            cwd=tmp_path, env=env, stdout=fout, stderr=ferr)

    def logs() -> str:
        return f"stdout:\n{out.read_text()[-2000:]}\nstderr:\n{err.read_text()[-3000:]}"

    try:
        deadline = time.monotonic() + FIRST_STATE_TIMEOUT_S
        while not received and time.monotonic() < deadline:
            assert proc.poll() is None, f"simulator exited with {proc.returncode}\n{logs()}"
            executor.spin_once(timeout_sec=0.1)
        assert received, f"no /joint_states in {FIRST_STATE_TIMEOUT_S:g} s\n{logs()}"
        msg = received[0]
        assert len(msg.name) == 6 and set(msg.name) == JOINTS, msg.name
        assert len(msg.position) == len(msg.velocity) == 6

        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"simulator still running {EXIT_TIMEOUT_S:g} s after SIGINT\n{logs()}")
        assert rc in (0, -signal.SIGINT), f"exit status {rc}\n{logs()}"
        assert "Traceback" not in err.read_text(), logs()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        executor.remove_node(node)
        node.destroy_node()

