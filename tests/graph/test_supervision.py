"""A stopped `dualarm study` leaves no node behind: SIGTERM is a clean stop (exit 143,
readable bag); after SIGKILL its node processes notice and stop by themselves, and
`dualarm bag recover` makes its bag readable."""

from __future__ import annotations

import contextlib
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


#: Bit of a signal in /proc/<pid>/status's pending masks (ShdPnd, SigPnd).
def _pending(pid: int, sig: int) -> bool:
    """Whether ``sig`` waits for delivery to ``pid`` (a stopped process keeps it there)."""
    status = Path(f"/proc/{pid}/status").read_text().splitlines()
    masks = [int(ln.split()[1], 16) for ln in status if ln.startswith(("ShdPnd:", "SigPnd:"))]
    return any(mask >> (sig - 1) & 1 for mask in masks)


def _node_pid(study_pid: int, name: str) -> int:
    """The study's node process running ``name`` (scenario, controller, simulator)."""
    for pid in _children(study_pid):
        argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        if any(arg.decode(errors="replace").endswith(name) for arg in argv[:3]):
            return pid
    raise AssertionError(f"no {name} node among {_children(study_pid)}")


def _await(predicate, what: str, timeout_s: float = 60.0, poll_s: float = 0.005) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"{what} within {timeout_s:g} s"
        time.sleep(poll_s)


#: (when the study is signalled, the signal): every phase of a study a bag is open in.
SIGNAL_POINTS = [("start-up", signal.SIGINT),
                 ("100 %", signal.SIGINT), ("100 %", signal.SIGTERM),
                 ("stopping nodes", signal.SIGINT), ("stopping nodes", signal.SIGTERM)]


@pytest.mark.parametrize(("when", "sig"), SIGNAL_POINTS,
                         ids=[f"{w}-{s.name}" for w, s in SIGNAL_POINTS])
def test_a_signal_at_any_point_leaves_every_bag_closed(tmp_path, domain_id, when, sig) -> None:
    """SIGINT/SIGTERM as the nodes start, as the progress says 100 % (draining, stopping
    the nodes, closing the bag, writing the report), or while the study waits for its
    node processes to stop: exit 130/143 and `dualarm bag info` reads the bag.

    "stopping nodes" is made certain by freezing the scenario node (SIGSTOP) half-way (it
    sent its latched schedule at the start, and /clock's writer keeps the last 10 without
    waiting for it): the study's SIGINT to it then stays pending, so the study is seen
    waiting for it when it is signalled; the node is let go (SIGCONT) right after. Frozen
    at 100 % instead, it had sometimes stopped already.
    """
    from dualarm_study import cli

    from .scenarios import short_scenario

    out = tmp_path / "run"
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path / "log")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "dualarm_study.cli", "study", "--controllers", "proposed",
         "--scenario", str(short_scenario(tmp_path, 2.0)), "--out", str(out),
         "--domain-id", str(domain_id)],
        cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    nodes: list[int] = []
    try:
        if when == "start-up":
            _await(lambda: len(_children(proc.pid)) == 3, "three node processes")
        else:
            _wait_for_line(proc, "(50 %)" if when == "stopping nodes" else "(100 %)", 120.0)
        nodes = _children(proc.pid)
        if when == "stopping nodes":
            frozen = _node_pid(proc.pid, "scenario")
            os.kill(frozen, signal.SIGSTOP)
            try:
                _await(lambda: _pending(frozen, signal.SIGINT), "the study stopping its nodes")
                proc.send_signal(sig)
            finally:
                with contextlib.suppress(ProcessLookupError):  # gone if the study died
                    os.kill(frozen, signal.SIGCONT)
        else:
            proc.send_signal(sig)
        code = proc.wait(60)
        rest = proc.stderr.read().decode(errors="replace")
        assert code == 128 + sig, rest
        assert "Traceback" not in rest, rest
        bags = sorted((out / "bags").iterdir())
        assert bags, "the study started no bag"
        for bag in bags:
            assert (bag / "metadata.yaml").is_file(), f"{bag} left unclosed:\n{rest}"
            assert cli.main(["bag", "info", str(bag)]) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in nodes:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
