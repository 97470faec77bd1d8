"""Shared fixtures: the repository's configuration, models built from it, and a private
DDS domain on localhost for every test that talks over rclpy."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from dualarm_description.model import build_model, load_description
from dualarm_msgs_util.dds import participant_defaults
from dualarm_msgs_util.domains import TEST_DOMAINS, release_domain_id
from dualarm_msgs_util.domains import claim_domain_id as claim

# Every test's DDS traffic stays on this machine, whatever the caller's environment
# says; set before any rclpy.init in this process and inherited by node processes.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
participant_defaults()

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
#: The shipped parameter files a node is started with (node_processes.params_file_args):
#: the robot (description, and the controller file with the one rate_hz), and the study.
ROBOT_FILES = (CONFIG / "dualarm.yaml", CONFIG / "controller.yaml")
STUDY_FILES = (*ROBOT_FILES, CONFIG / "study_paper.yaml")


def dualarm(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    """Run the `dualarm` command line as a user would, in its own process."""
    return subprocess.run([sys.executable, "-m", "dualarm_study.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def dualarm_in_process(capsys: pytest.CaptureFixture[str], *args: str
                       ) -> subprocess.CompletedProcess:
    """`dualarm ARGS` run in this process (cli.main), its status and output as `dualarm`'s;
    for what is not about the process itself (no start-up cost)."""
    from dualarm_study.cli import main

    capsys.readouterr()
    try:
        code = main(list(args))
    except SystemExit as exc:  # argparse reports its errors by exiting
        code = exc.code
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(["dualarm", *args], code, out, err)


def assert_one_line_error(result: subprocess.CompletedProcess, *needles: str) -> None:
    """Status 2, no traceback, one `dualarm: error:` line holding every needle."""
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("dualarm: error:")]
    assert len(lines) == 1, result.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


@pytest.fixture(scope="session")
def description():
    return load_description(CONFIG / "dualarm.yaml")


@pytest.fixture()
def nominal_arms(description):
    return build_model(description)


@pytest.fixture()
def plant_arms(description):
    return build_model(description, plant=True)


_counter = [0]


def claim_domain_id() -> tuple[int, int]:
    """A test's own domain id (dualarm_msgs_util.domains, the tests' range)."""
    _counter[0] += 1
    return claim(TEST_DOMAINS, os.getpid() * 13 + _counter[0])


@pytest.fixture
def domain_id() -> Iterator[int]:
    """A claimed, unused domain id (not initialised)."""
    did, fd = claim_domain_id()
    try:
        yield did
    finally:
        release_domain_id(fd)


@pytest.fixture
def ros_domain(domain_id: int) -> Iterator[int]:
    """rclpy initialised on a private domain; shut down afterwards."""
    rclpy.init(args=[], domain_id=domain_id)
    try:
        yield domain_id
    finally:
        rclpy.try_shutdown()


@pytest.fixture
def executor(ros_domain: int) -> Iterator[SingleThreadedExecutor]:
    """A SingleThreadedExecutor on the test's private domain."""
    ex = SingleThreadedExecutor()
    try:
        yield ex
    finally:
        ex.shutdown(5.0)
