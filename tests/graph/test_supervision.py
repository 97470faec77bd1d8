"""A stopped `dualarm study` leaves no node behind: SIGTERM is a clean stop (exit 143,
readable bag); after SIGKILL its node processes notice and stop by themselves, and
`dualarm bag recover` makes its bag readable."""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from dualarm_msgs_util import topics

REPO = Path(__file__).resolve().parents[2]
#: Generous: a supervised node polls its parent every 0.2 s, then shuts down rclpy.
NODE_EXIT_TIMEOUT_S = 20.0


def _children(pid: int) -> list[int]:
    kids: list[int] = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        kids += [int(k) for k in (task / "children").read_text().split()]
    return kids


def _alive(pid: int) -> bool:
    """Running, not a zombie waiting to be reaped."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except FileNotFoundError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _wait_for_line(proc: subprocess.Popen, needle: str, timeout_s: float) -> str:
    """Read the process's stderr until a line holds ``needle``; all of it so far."""
    seen = ""
    deadline = time.monotonic() + timeout_s
    while needle not in seen:
        left = deadline - time.monotonic()
        assert left > 0 and proc.poll() is None, f"no {needle!r} in:\n{seen}"
        ready, _, _ = select.select([proc.stderr], [], [], left)
        if ready:
            seen += os.read(proc.stderr.fileno(), 65536).decode(errors="replace")
    return seen


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_a_stopped_study_leaves_no_node_running(tmp_path, domain_id, sig) -> None:
    out = tmp_path / "run"
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path / "log")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "dualarm_study.cli", "study", "--controllers", "proposed",
         "--out", str(out), "--domain-id", str(domain_id)],
        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    nodes: list[int] = []
    try:
        # The first progress line: the graph runs and the bag is being written.
        _wait_for_line(proc, "proposed: ", 120.0)
        nodes = _children(proc.pid)
        assert len(nodes) == 3, nodes
        proc.send_signal(sig)
        code = proc.wait(60)
        rest = proc.stderr.read().decode(errors="replace")
        deadline = time.monotonic() + NODE_EXIT_TIMEOUT_S
        while any(map(_alive, nodes)) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [p for p in nodes if _alive(p)], "node processes outlived the study"
        if sig == signal.SIGTERM:
            assert code == 128 + signal.SIGTERM, rest
            assert "terminated" in rest and "Traceback" not in rest, rest
        else:
            assert code == -signal.SIGKILL
            # The study's own recorder died with it: its bag is rebuilt from what was flushed.
            done = subprocess.run([sys.executable, "-m", "dualarm_study.cli", "bag",
                                   "recover", str(out / "bags" / "proposed")], cwd=REPO,
                                  capture_output=True, text=True, timeout=60)
            assert done.returncode == 0, done.stderr
        with Reader(out / "bags" / "proposed") as bag:
            states = [c for c in bag.connections if c.topic == topics.JOINT_STATES.name]
            assert states and sum(c.msgcount for c in states) > 0
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in nodes:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
