"""Missing, truncated or corrupted bags: BagError naming the file; the CLI says it in one line."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import BagError, read_bag
from dualarm_msgs_util.bag_writer import write_messages
from dualarm_study.cli import main as dualarm

from .conftest import cdr, clock, joint_state

PERIOD_NS = 10_000_000
N = 200


def _bag(path: Path, storage: str) -> Path:
    msgs = [m for i in range(N) for m in (
        (tp.CLOCK, i * PERIOD_NS, cdr(clock(i, PERIOD_NS), tp.CLOCK.ros_type)),
        (tp.JOINT_STATES, i * PERIOD_NS, cdr(joint_state(i, ["j1", "j2"], PERIOD_NS),
                                             tp.JOINT_STATES.ros_type)))]
    return write_messages(path, msgs, storage)


def _storage_file(bag: Path) -> Path:
    return next(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3"))


def _truncate(data: bytes) -> bytes:
    return data[: len(data) // 2]


def _garble(data: bytes) -> bytes:
    third = len(data) // 3
    return data[:third] + b"\xff" * 4096 + data[third + 4096:]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("damage", [_truncate, _garble], ids=["truncated", "corrupted"])
def test_damaged_bag_names_the_file(tmp_path: Path, storage: str,
                                    damage: Callable[[bytes], bytes]) -> None:
    bag = _bag(tmp_path / "good", storage)
    assert len(read_bag(bag).messages) == 2 * N
    bad = tmp_path / "bad"
    shutil.copytree(bag, bad)
    f = _storage_file(bad)
    f.write_bytes(damage(f.read_bytes()))
    with pytest.raises(BagError, match=str(f)):
        read_bag(bad)


def test_missing_bag_and_missing_metadata(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=str(tmp_path / "nope")):
        read_bag(tmp_path / "nope")
    bag = _bag(tmp_path / "b", "mcap")
    (bag / "metadata.yaml").unlink()
    with pytest.raises(BagError, match="no metadata.yaml"):
        read_bag(bag)


def test_unknown_topic_is_named(tmp_path: Path) -> None:
    bag = _bag(tmp_path / "b", "mcap")
    with pytest.raises(BagError, match="no topic /nope in the bag"):
        read_bag(bag, ["/nope"])


def _one_line(capsys: pytest.CaptureFixture[str], *needles: str) -> None:
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("dualarm: error:")]
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_cli_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _bag(tmp_path / "b", "mcap")
    f = _storage_file(bag)
    f.write_bytes(_truncate(f.read_bytes()))
    assert dualarm(["report", str(bag), "--out", str(tmp_path / "r")]) == 2
    _one_line(capsys, str(f))
    assert dualarm(["report", str(tmp_path / "missing")]) == 2
    _one_line(capsys, str(tmp_path / "missing"))
    assert dualarm(["replay", str(tmp_path / "missing")]) == 2
    _one_line(capsys, str(tmp_path / "missing"))
    assert dualarm(["record", "--topics", "/nope", "--out", str(tmp_path / "x")]) == 2
    _one_line(capsys, "/nope")
    good = _bag(tmp_path / "g", "mcap")
    assert dualarm(["replay", str(good), "--topics", "/nope"]) == 2
    _one_line(capsys, "/nope")
    # a bag without the controller's topics cannot be reported on
    assert dualarm(["report", str(good), "--out", str(tmp_path / "r2")]) == 2
    _one_line(capsys, str(good), tp.EFFORT_COMMANDS.name)


def test_metadata_that_is_not_utf8_is_named(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    bag = _bag(tmp_path / "b", "mcap")
    meta = bag / "metadata.yaml"
    text = meta.read_text().replace("ros_distro: rosbags", "ros_distro: jazzy-café")
    meta.write_bytes(text.encode("latin-1"))  # what an editor saving Latin-1 leaves
    assert b"\xe9" in meta.read_bytes()
    with pytest.raises(BagError, match=f"{meta}: not UTF-8"):
        read_bag(bag)
    assert dualarm(["report", str(bag), "--out", str(tmp_path / "r")]) == 2
    _one_line(capsys, str(meta), "UTF-8")
    # the storage file is intact: recover rebuilds the metadata from it
    assert dualarm(["bag", "recover", str(bag)]) == 0
    capsys.readouterr()
    assert len(read_bag(bag).messages) == 2 * N


@pytest.mark.parametrize("dropped, needle", [
    (tp.JOINT_STATES, f"no {tp.JOINT_STATES.name} messages"),
    (tp.FAULTS, f"no {tp.FAULTS.name} messages"),
], ids=["no joint states", "no fault schedule"])
def test_report_on_a_bag_it_cannot_split_into_phases_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], study_source_bag,
        dropped: tp.TopicSpec, needle: str) -> None:
    """Without the schedule the report had no phase: an empty table, and exit 0."""
    bag = study_source_bag("proposed", tmp_path / "b", 100, drop=(dropped,))
    assert dualarm(["report", str(bag), "--out", str(tmp_path / "r"), "--no-figures"]) == 2
    _one_line(capsys, str(bag), needle)
    assert not (tmp_path / "r" / "metrics.json").exists()
