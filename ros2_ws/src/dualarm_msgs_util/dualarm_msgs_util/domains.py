"""Private ROS domain ids, claimed with a lock file each so that runs side by side never cross.

Tests, benchmarks and `dualarm study` (when no domain is given) each take a free id from
their own range; a claim holds until it is released or the process exits.
"""

from __future__ import annotations

import argparse
import fcntl
import os

from .errors import ConfigError, GraphError

DOMAIN_ENV = "ROS_DOMAIN_ID"
#: Fast DDS's default port mapping (RTPS): a participant of domain D listens on
#: PORT_BASE + DOMAIN_GAIN * D plus an offset of at most LARGEST_PORT_OFFSET (unicast user
#: traffic); a UDP port is at most MAX_UDP_PORT. Past the largest such D Fast DDS exits
#: the process with "Calculated port number is too high".
PORT_BASE = 7400
DOMAIN_GAIN = 250
LARGEST_PORT_OFFSET = 11
MAX_UDP_PORT = 65535
MAX_DOMAIN_ID = (MAX_UDP_PORT - PORT_BASE - LARGEST_PORT_OFFSET) // DOMAIN_GAIN  # 232
DOMAIN_IDS = range(MAX_DOMAIN_ID + 1)

#: Where the lock files live (one per domain id, shared by every dualarm process here).
LOCK_DIR = "/tmp/dualarm-domains"
#: Ranges by user: tests claim from the first, benchmarks from the second, studies the third.
TEST_DOMAINS = range(20, 200)
BENCH_DOMAINS = range(200, 215)
STUDY_DOMAINS = range(215, 233)


def _domain_id(text: str) -> int:
    """A domain id from text; ValueError saying what is wrong."""
    try:
        value = int(text)
    except ValueError:
        raise ValueError(f"expected an integer 0..{MAX_DOMAIN_ID}, got {text!r}") from None
    if value not in DOMAIN_IDS:
        raise ValueError(f"{value} is outside 0..{MAX_DOMAIN_ID}, the domains Fast DDS "
                         f"maps to UDP ports ({PORT_BASE} + {DOMAIN_GAIN}·id + offsets "
                         f"<= {MAX_UDP_PORT})")
    return value


def domain_id_arg(text: str) -> int:
    """argparse type of a --domain-id: 0..MAX_DOMAIN_ID (argparse names the flag)."""
    try:
        return _domain_id(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def env_domain_id() -> int | None:
    """ROS_DOMAIN_ID, checked as a --domain-id is; None when unset or empty (rcl's 0).

    Raises:
        ConfigError: naming ROS_DOMAIN_ID and its value.
    """
    text = os.environ.get(DOMAIN_ENV, "").strip()
    if not text:
        return None
    try:
        return _domain_id(text)
    except ValueError as exc:
        raise ConfigError(DOMAIN_ENV, "", str(exc)) from None


def domain_id_or_env(given: int | None) -> int | None:
    """The domain a tool joins: ``given`` (a checked --domain-id), else ROS_DOMAIN_ID
    checked, else None (rcl's default)."""
    return given if given is not None else env_domain_id()


def claim_domain_id(ids: range, start: int | None = None) -> tuple[int, int]:
    """Claim the first free id of ``ids`` from ``start`` on (default: by pid).

    Returns (domain id, lock file descriptor); give it back with release_domain_id.

    Raises:
        GraphError: every id of the range is held, or the lock files cannot be made.
    """
    first = os.getpid() if start is None else start
    path = LOCK_DIR
    try:  # the environment may refuse (another user's lock folder or files)
        os.makedirs(LOCK_DIR, exist_ok=True)
        for k in range(len(ids)):
            did = ids[(first + k) % len(ids)]
            path = os.path.join(LOCK_DIR, f"{did}.lock")
            fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            return did, fd
    except OSError as exc:
        raise GraphError(f"{path}: cannot claim a ROS domain id there "
                         f"({exc.strerror or exc}); pass one explicitly") from None
    raise GraphError(f"no free ROS domain id in {ids.start}..{ids.stop - 1} "
                     "(other runs hold them); pass one explicitly")


def release_domain_id(fd: int) -> None:
    """Give a claimed domain id back."""
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)
