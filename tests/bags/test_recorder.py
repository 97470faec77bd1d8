"""The recorder: every message written as received, in a bag Jazzy and rosbags read."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from rclpy.executors import Executor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rosbags.rosbag2 import Reader

from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import read_bag, typestore
from dualarm_msgs_util.bag_recorder import Recorder
from dualarm_msgs_util.node_main import spin_until
from dualarm_sim.fault_messages import encode

from .conftest import cdr, clock, joint_state, wait_for_acks

JOINTS = ["arm1_joint1", "arm1_joint2", "arm1_joint3", "arm2_joint1", "arm2_joint2",
          "arm2_joint3"]
PERIOD_NS = 10_000_000
N_STATES, N_FAULTS = 50, 3
RECORDED = [tp.CLOCK, tp.JOINT_STATES, tp.FAULTS]
WAIT_S = 20.0


def _publish_run(pubs: dict, n: int, faults: list[bytes]) -> dict[str, list[tuple[int, bytes]]]:
    """Publish faults up front, then n (clock, state) pairs; returns what was sent."""
    sent: dict[str, list[tuple[int, bytes]]] = {s.name: [] for s in RECORDED}
    for data in faults:
        pubs[tp.FAULTS.name].publish(data)
        sent[tp.FAULTS.name].append((0, data))
    for i in range(n):
        for spec, msg in ((tp.CLOCK, clock(i, PERIOD_NS)),
                          (tp.JOINT_STATES, joint_state(i, JOINTS, PERIOD_NS))):
            data = cdr(msg, spec.ros_type)
            pubs[spec.name].publish(data)
            sent[spec.name].append((i * PERIOD_NS, data))
    for pub in pubs.values():
        wait_for_acks(pub)
    return sent


def _publishers(node: Node) -> dict:
    """The contract's reliability and durability with keep-all history, as the replayer
    publishes: /clock's keep-last 10 would let a 50-sample burst overwrite samples a
    reader in another process has not acknowledged yet."""
    return {s.name: node.create_publisher(tp.message_class(s.ros_type), s.name,
                                          tp.with_history(s.qos, HistoryPolicy.KEEP_ALL))
            for s in RECORDED}


def _fault_messages() -> list[bytes]:
    """A schedule whose onsets (the messages' stamps) lie ahead of the /clock it is sent at."""
    return [cdr(encode(10.0 * k, {"direction.arm1_joint1": -1.0}, complete=True,
                       source="/scenario", phase=f"p{k}", index=k, count=N_FAULTS),
                tp.FAULTS.ros_type) for k in range(N_FAULTS)]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_in_process_recording_keeps_every_message_byte_for_byte(
        executor: Executor, tmp_path: Path, storage: str) -> None:
    talker = Node("talker")
    pubs = _publishers(talker)
    faults = _fault_messages()
    for data in faults:  # before the recorder exists: transient-local must still reach it
        pubs[tp.FAULTS.name].publish(data)
    rec_node = Node("recorder")
    bag_dir = tmp_path / "run"
    recorder = Recorder(rec_node, bag_dir, RECORDED, storage)
    executor.add_node(talker)
    executor.add_node(rec_node)
    # the latched schedule is taken before any /clock: recorded at sim time 0, whatever
    # the onsets in its stamps
    assert spin_until(executor, lambda: recorder.counts[tp.FAULTS.name] == N_FAULTS, WAIT_S)
    assert spin_until(executor, lambda: all(
        p.get_subscription_count() for p in pubs.values()), WAIT_S)
    sent = _publish_run(pubs, N_STATES, [])
    sent[tp.FAULTS.name] = [(0, d) for d in faults]
    expected = {tp.CLOCK.name: N_STATES, tp.JOINT_STATES.name: N_STATES,
                tp.FAULTS.name: N_FAULTS}
    # every topic: rclpy's executor takes one sample per spin, in subscription order
    # (/clock last), so the last /clock can still be queued after the last state
    assert spin_until(executor, lambda: recorder.counts == expected, WAIT_S)
    recorder.close()
    assert recorder.counts == expected

    with Reader(bag_dir) as reader:  # rosbags' own reader, independent of read_bag
        got: dict[str, list[tuple[int, bytes]]] = {s.name: [] for s in RECORDED}
        for conn, t_ns, data in reader.messages():
            got[conn.topic].append((t_ns, bytes(data)))
        types = {c.topic: c.msgtype for c in reader.connections}
    assert types == {s.name: s.ros_type for s in RECORDED}
    for name in got:
        assert sorted(got[name]) == sorted(sent[name]), name  # stamps and bytes
    assert [t for t, _ in sorted(got[tp.JOINT_STATES.name])] == [
        i * PERIOD_NS for i in range(N_STATES)]
    contents = read_bag(bag_dir)
    assert {n: t.count for n, t in contents.topics.items()} == recorder.counts
    msg = typestore().deserialize_cdr(contents.of(tp.JOINT_STATES.name)[-1][1],
                                              tp.JOINT_STATES.ros_type)
    assert list(msg.name) == JOINTS


def test_metadata_is_what_jazzy_reads(executor: Executor, tmp_path: Path) -> None:
    """Version 9, QoS as a YAML list with string enums, RIHS01 hashes, cdr; mcap schemas
    hold the .msg definitions and channels the QoS and topic_type_hash."""
    node = Node("recorder")
    Recorder(node, tmp_path / "b", RECORDED).close()
    # the RIHS01 hashes rclpy itself announces for these types
    _publishers(node)
    executor.add_node(node)
    announced: dict[str, str] = {}

    def _announced() -> bool:
        for s in RECORDED:
            infos = node.get_publishers_info_by_topic(s.name)
            if infos:
                announced[s.name] = str(infos[0].topic_type_hash)
        return len(announced) == len(RECORDED)

    assert spin_until(executor, _announced, WAIT_S)
    assert announced == {s.name: typestore().hash_rihs01(s.ros_type) for s in RECORDED}
    meta = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    topics = {t["topic_metadata"]["name"]: t["topic_metadata"]
              for t in info["topics_with_message_count"]}
    faults = topics[tp.FAULTS.name]
    assert faults["serialization_format"] == "cdr"
    assert faults["type_description_hash"] == announced[tp.FAULTS.name]
    (qos,) = faults["offered_qos_profiles"]
    assert (qos["history"], qos["depth"], qos["reliability"], qos["durability"],
            qos["liveliness"]) == ("keep_last", 100, "reliable", "transient_local", "automatic")
    mcap = next((tmp_path / "b").glob("*.mcap"))
    with Reader(mcap) as reader:  # the mcap file alone: schemas and channel metadata
        conns = {c.topic: c for c in reader.connections}
    js = conns[tp.JOINT_STATES.name]
    assert "float64[] position" in js.msgdef.data  # the .msg text...
    assert "MSG: std_msgs/Header" in js.msgdef.data  # ...with its dependencies
    assert js.ext.offered_qos_profiles[0].depth == tp.JOINT_STATES.qos.depth
    raw = mcap.read_bytes()
    assert b"topic_type_hash" in raw and announced[tp.CLOCK.name].encode() in raw


@pytest.mark.parametrize(("sig", "storage"), [(signal.SIGINT, "mcap"),
                                              (signal.SIGTERM, "sqlite3")],
                         ids=["sigint-mcap", "sigterm-sqlite3"])
def test_signal_mid_recording_leaves_a_readable_bag(executor: Executor, ros_domain: int,
                                                    tmp_path: Path, sig: int,
                                                    storage: str) -> None:
    bag_dir = tmp_path / "sig"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen(
        [sys.executable, "-m", "dualarm_msgs_util.recorder_node", "--out", str(bag_dir),
         "--domain-id", str(ros_domain), "--storage", storage, "--topics",
         *[s.name for s in RECORDED]], env=env, stderr=subprocess.PIPE, text=True)
    try:
        talker = Node("talker")
        pubs = _publishers(talker)
        executor.add_node(talker)
        assert spin_until(executor, lambda: all(
            p.get_subscription_count() for p in pubs.values()), WAIT_S), "recorder not found"
        sent = _publish_run(pubs, N_STATES, _fault_messages())
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + sig, err  # as a shell reports it: 130, 143
    contents = read_bag(bag_dir)
    for name, msgs in sent.items():
        if name == tp.FAULTS.name:  # header-less: stamped with the /clock taken before it
            assert [d for _, d in contents.of(name)] == [d for _, d in msgs]
        else:
            assert sorted(contents.of(name)) == sorted(msgs), name
