"""Shared fixtures: the repository's configuration, models built from it, and a private
DDS domain on localhost for every test that talks over rclpy."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from dualarm_sim.model import build_model, load_description

# Every test's DDS traffic stays on this machine, whatever the caller's environment
# says; set before any rclpy.init in this process and inherited by node processes.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"


@pytest.fixture(scope="session")
def description():
    return load_description(CONFIG / "dualarm.yaml")


@pytest.fixture()
def nominal_arms(description):
    return build_model(description)


@pytest.fixture()
def plant_arms(description):
    return build_model(description, plant=True)


_LOCK_DIR = "/tmp/dualarm-test-domains"
_counter = [0]


def claim_domain_id() -> tuple[int, int]:
    """Claim a domain id in 20..229 with an exclusive file lock, so parallel runs never cross."""
    os.makedirs(_LOCK_DIR, exist_ok=True)
    start = (os.getpid() * 13 + _counter[0]) % 210
    _counter[0] += 1
    for k in range(210):
        did = 20 + (start + k) % 210
        fd = os.open(f"{_LOCK_DIR}/{did}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        return did, fd
    raise RuntimeError("no free DDS domain id for the test")


def release_domain_id(fd: int) -> None:
    """Give the domain id back."""
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)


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
