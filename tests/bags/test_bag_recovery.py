"""`dualarm bag recover` on the files a killed writer leaves: real bags written by our
writer, copied while it is still open (what a SIGKILL leaves on disk), then cut.

The process-level kill is in test_recorder_signals.py; here the cuts are exact, so the
recovered counts and the discarded bytes are known.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import BagError, read_bag
from dualarm_msgs_util.bag_recovery import recover_bag
from dualarm_msgs_util.bag_writer import add_topic, open_writer, write_messages
from dualarm_study.cli import main as dualarm

from .conftest import cdr, clock, joint_state

PERIOD_NS = 10_000_000
#: Messages per flush (one (clock, state) pair each step), and flushes before the "kill".
STEPS_PER_FLUSH = 25
FLUSHES = 4
UNFLUSHED_STEPS = 10
TOPICS = [tp.CLOCK, tp.JOINT_STATES, tp.FAULTS]
SPILL_CACHE_PAGES = 2


def _step(i: int) -> list[tuple[tp.TopicSpec, int, bytes]]:
    t_ns = i * PERIOD_NS
    return [(tp.CLOCK, t_ns, cdr(clock(i, PERIOD_NS), tp.CLOCK.ros_type)),
            (tp.JOINT_STATES, t_ns, cdr(joint_state(i, ["j1", "j2"], PERIOD_NS),
                                        tp.JOINT_STATES.ros_type))]


def _killed_copy(tmp_path: Path, storage: str) -> tuple[Path, list[int]]:
    """A bag as a writer killed mid-recording leaves it, and the byte size of the storage
    file after each flush. Written like bag_recorder.Recorder: topics flushed first, then a flush
    every STEPS_PER_FLUSH steps; UNFLUSHED_STEPS more are written but never flushed."""
    live = tmp_path / "live"
    writer = open_writer(live, storage)
    conns = {s.name: add_topic(writer, s) for s in TOPICS}
    writer.storage.flush()
    source = next(live.iterdir())
    sizes = [source.stat().st_size]
    try:
        for k in range(FLUSHES):
            for i in range(k * STEPS_PER_FLUSH, (k + 1) * STEPS_PER_FLUSH):
                for spec, t_ns, data in _step(i):
                    writer.write(conns[spec.name], t_ns, data)
            writer.storage.flush()
            sizes.append(source.stat().st_size)
        if storage == "sqlite3":  # a tiny page cache spills the open transaction to the WAL
            writer.storage.conn.execute(f"PRAGMA cache_size={SPILL_CACHE_PAGES}")
        for i in range(FLUSHES * STEPS_PER_FLUSH, (FLUSHES + UNFLUSHED_STEPS) * STEPS_PER_FLUSH):
            for spec, t_ns, data in _step(i):
                writer.write(conns[spec.name], t_ns, data)
        killed = tmp_path / "killed"
        killed.mkdir()
        for f in live.iterdir():  # the db3 with its -wal and -shm, or the mcap
            shutil.copy(f, killed / f.name.replace("live", "killed"))
    finally:
        writer.close()
    return killed, sizes


def _states(bag: Path) -> list[int]:
    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == tp.JOINT_STATES.name]
        return [t // PERIOD_NS for _, t, _ in reader.messages(conns)]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_killed_bag_keeps_every_flushed_message(tmp_path: Path, storage: str) -> None:
    bag, _ = _killed_copy(tmp_path, storage)
    with pytest.raises(BagError, match="no metadata.yaml"):
        read_bag(bag)
    recovery = recover_bag(bag)
    assert recovery.damaged
    flushed = FLUSHES * STEPS_PER_FLUSH
    assert recovery.counts == {tp.CLOCK.name: flushed, tp.JOINT_STATES.name: flushed,
                               tp.FAULTS.name: 0}
    assert _states(bag) == list(range(flushed))
    contents = read_bag(bag)
    assert set(contents.topics) == {s.name for s in TOPICS}  # a topic with no message too
    assert contents.topics[tp.FAULTS.name].qos == tp.FAULTS.qos  # recorded QoS kept
    suffix = ".mcap" if storage == "mcap" else ".db3"
    assert (bag / f"killed{suffix}.damaged").is_file()  # the original, untouched
    assert not (bag / ".recovering").exists()
    if storage == "sqlite3":  # the unflushed rows reached the WAL but were never committed
        assert recovery.discarded_bytes > 0 and "write-ahead log" in recovery.describe()
        assert not any(p.name.endswith(("-wal", "-shm")) for p in bag.iterdir())


def test_mcap_cut_inside_a_chunk_keeps_the_chunks_before(tmp_path: Path) -> None:
    bag, sizes = _killed_copy(tmp_path, "mcap")
    f = bag / "killed.mcap"
    assert f.stat().st_size == sizes[-1]  # unflushed steps are not in the file
    cut = (sizes[2] + sizes[3]) // 2  # in the middle of the third flush's chunk
    f.write_bytes(f.read_bytes()[:cut])
    recovery = recover_bag(bag)
    assert recovery.discarded_bytes == cut - sizes[2]
    assert f"from offset {sizes[2]}" in recovery.describe()
    assert _states(bag) == list(range(2 * STEPS_PER_FLUSH))


def test_mcap_killed_before_anything_was_written(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / "empty"
    bag.mkdir()
    (bag / "empty.mcap").write_bytes(b"")
    assert dualarm(["bag", "recover", str(bag)]) == 2
    err = capsys.readouterr().err
    assert str(bag / "empty.mcap") in err and "nothing to recover" in err, err


def test_complete_bag_is_left_alone(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = write_messages(tmp_path / "good", [m for i in range(20) for m in _step(i)])
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in bag.iterdir()}
    assert dualarm(["bag", "recover", str(bag)]) == 0
    assert "not damaged" in capsys.readouterr().out
    assert {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in bag.iterdir()} == before


def test_not_a_bag_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "photos"
    folder.mkdir()
    (folder / "cat.jpg").write_bytes(b"\xff\xd8")
    for target in (folder, tmp_path / "missing"):
        assert dualarm(["bag", "recover", str(target)]) == 2
        lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("dualarm:")]
        assert len(lines) == 1 and str(target) in lines[0], lines
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "fake.mcap").write_bytes(b"not an mcap at all")
    assert dualarm(["bag", "recover", str(fake)]) == 2
    assert "not an mcap file" in capsys.readouterr().err


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_being_written_is_refused(tmp_path: Path, storage: str) -> None:
    writer = open_writer(tmp_path / "live", storage)
    try:
        add_topic(writer, tp.CLOCK)
        writer.storage.flush()
        with pytest.raises(BagError, match="still writing"):
            recover_bag(tmp_path / "live")
    finally:
        writer.close()
    assert not recover_bag(tmp_path / "live").damaged  # closed: complete
