"""Private ROS domain ids, claimed with a lock file each so that runs side by side never cross.

Tests, benchmarks and `dualarm study` (when no domain is given) each take a free id from
their own range; a claim holds until it is released or the process exits.
"""

from __future__ import annotations

import fcntl
import os

#: Where the lock files live (one per domain id, shared by every dualarm process here).
LOCK_DIR = "/tmp/dualarm-domains"
#: Ranges by user: tests claim from the first, benchmarks from the second, studies the third.
TEST_DOMAINS = range(20, 200)
BENCH_DOMAINS = range(200, 215)
STUDY_DOMAINS = range(215, 233)


class NoFreeDomainError(RuntimeError):
    """Every domain id of the range is claimed by another run."""


def claim_domain_id(ids: range, start: int | None = None) -> tuple[int, int]:
    """Claim the first free id of ``ids`` from ``start`` on (default: by pid).

    Returns (domain id, lock file descriptor); give it back with release_domain_id.

    Raises:
        NoFreeDomainError: every id of the range is held.
    """
    os.makedirs(LOCK_DIR, exist_ok=True)
    first = os.getpid() if start is None else start
    for k in range(len(ids)):
        did = ids[(first + k) % len(ids)]
        fd = os.open(os.path.join(LOCK_DIR, f"{did}.lock"), os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        return did, fd
    raise NoFreeDomainError(f"no free ROS domain id in {ids.start}..{ids.stop - 1} "
                            "(other runs hold them); pass one explicitly")


def release_domain_id(fd: int) -> None:
    """Give a claimed domain id back."""
    fcntl.flock(fd, fcntl.LOCK_UN)
    os.close(fd)
