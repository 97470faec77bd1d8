"""`dualarm record` as a real process under a 1 kHz graph: a stop signal ends it promptly
with a complete bag, and after SIGKILL `dualarm bag recover` rebuilds what it wrote.

The talker in this process publishes /clock and /joint_states at RATE_HZ (state i
stamped i periods in), so the bag's stamps say which samples were kept. How fast the
recorder stops is measured in bench/bench_recorder.py; here it only has to be gone
within EXIT_TIMEOUT_S (before the fix it drained for as long as the graph published).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rosbags.rosbag2 import Reader

from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import read_bag
from dualarm_study.cli import main as dualarm

from .conftest import clock, joint_state

JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
RATE_HZ = 1000.0
PERIOD_NS = 1_000_000
#: States published before the signal (about this many ms of recording).
STATES_BEFORE_STOP = 800
#: Before SIGKILL: long enough that samples older than KILL_AGE_S exist.
STATES_BEFORE_KILL = 2000
KILL_AGE_S = 1.0
RECOVERED_FRACTION = 0.95
EXIT_TIMEOUT_S = 5.0
WAIT_S = 20.0
PUBLISH_NAP_S = 0.001
RECORDED = [tp.CLOCK, tp.JOINT_STATES]


class Talker:
    """Publishes (clock, state) pairs at RATE_HZ on a thread; remembers each state's
    publication time (monotonic s), index = stamp / PERIOD_NS."""

    def __init__(self) -> None:
        self.node = Node("talker")
        self.pubs = {s.name: self.node.create_publisher(
            tp.message_class(s.ros_type), s.name, tp.with_history(s.qos, HistoryPolicy.KEEP_ALL))
            for s in RECORDED}
        self.sent_at: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def wait_matched(self, proc: subprocess.Popen) -> None:
        deadline = time.monotonic() + WAIT_S
        while not all(p.get_subscription_count() for p in self.pubs.values()):
            assert proc.poll() is None, proc.communicate()[1]
            assert time.monotonic() < deadline, "the recorder's readers never matched"
            time.sleep(0.05)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self._stop.is_set():
            due = int((time.monotonic() - t0) * RATE_HZ)
            while len(self.sent_at) < due:
                i = len(self.sent_at)
                self.pubs[tp.CLOCK.name].publish(clock(i, PERIOD_NS))
                self.pubs[tp.JOINT_STATES.name].publish(joint_state(i, JOINTS, PERIOD_NS))
                self.sent_at.append(time.monotonic())
            time.sleep(PUBLISH_NAP_S)

    def wait_sent(self, n: int) -> None:
        deadline = time.monotonic() + WAIT_S
        while len(self.sent_at) < n:
            assert time.monotonic() < deadline, f"published {len(self.sent_at)} of {n}"
            time.sleep(0.01)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(WAIT_S)
        self.node.destroy_node()


def _start_recorder(domain: int, bag: Path, storage: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path), ROS_DOMAIN_ID=str(domain))
    return subprocess.Popen(
        [sys.executable, "-m", "dualarm_study.cli", "record", "--out", str(bag),
         "--domain-id", str(domain), "--storage", storage, "--topics",
         *[s.name for s in RECORDED]], env=env, stderr=subprocess.PIPE, text=True)


def _state_indices(bag: Path) -> list[int]:
    """The recorded states' indices, read with rosbags' own Reader."""
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == tp.JOINT_STATES.name]
        return [t // PERIOD_NS for _, t, _ in reader.messages(conns)]


def _finish(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.kill()
        proc.communicate()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_stop_signal_while_the_graph_publishes(ros_domain: int, tmp_path: Path, storage: str,
                                               sig: int) -> None:
    bag = tmp_path / "run"
    proc = _start_recorder(ros_domain, bag, storage)
    talker = Talker()
    try:
        talker.wait_matched(proc)
        talker.start()
        talker.wait_sent(STATES_BEFORE_STOP)
        sent_before = len(talker.sent_at)
        proc.send_signal(sig)
        try:
            _, err = proc.communicate(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"dualarm record still running {EXIT_TIMEOUT_S} s after "
                        f"{signal.Signals(sig).name} while the graph publishes")
    finally:
        talker.stop()
        _finish(proc)
    assert proc.returncode == 128 + sig, err  # 130 / 143, as a shell reports a signal
    summary = [ln for ln in err.splitlines() if "kept" in ln]
    assert len(summary) == 1 and str(bag) in summary[0], err
    assert signal.Signals(sig).name in summary[0] and "Traceback" not in err, err
    assert sorted(p.name for p in bag.iterdir()) == sorted(
        ["metadata.yaml", f"run.{'mcap' if storage == 'mcap' else 'db3'}"])  # no WAL left
    recorded = _state_indices(bag)
    assert len(recorded) == len(set(recorded))
    # everything published before the signal is in the bag (the ones in flight too)
    assert set(range(sent_before)) <= set(recorded)
    assert len(read_bag(bag).of(tp.CLOCK.name)) >= sent_before  # and reads as a whole


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_killed_recorder_is_recovered(ros_domain: int, tmp_path: Path, storage: str,
                                      capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "run"
    proc = _start_recorder(ros_domain, bag, storage)
    talker = Talker()
    try:
        talker.wait_matched(proc)
        talker.start()
        talker.wait_sent(STATES_BEFORE_KILL)
        killed_at = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(EXIT_TIMEOUT_S)
        sent_at = list(talker.sent_at)
    finally:
        talker.stop()
        _finish(proc)
    assert not (bag / "metadata.yaml").exists()  # what a kill leaves: no metadata
    with pytest.raises(FileNotFoundError):  # rosbags cannot read it as it is
        Reader(bag)
    capsys.readouterr()
    assert dualarm(["bag", "recover", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "rebuilt" in out and tp.JOINT_STATES.name in out and "discarded" in out, out
    old = {i for i, t in enumerate(sent_at) if t < killed_at - KILL_AGE_S}
    assert len(old) >= STATES_BEFORE_KILL / 4  # not vacuous: ~1 s of states are that old
    recorded = set(_state_indices(bag))
    assert len(old & recorded) >= RECOVERED_FRACTION * len(old), (len(old & recorded),
                                                                  len(old))
    counts = {n: t.count for n, t in read_bag(bag).topics.items()}  # what `report` reads
    assert counts[tp.JOINT_STATES.name] == len(recorded)
    assert dualarm(["bag", "recover", str(bag)]) == 0  # now complete: left alone
    assert "not damaged" in capsys.readouterr().out
