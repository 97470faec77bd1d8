"""ros_discovery_info: the bytes ROS 2 expects, and a live announcement read back over DDS.

``ros2 node list`` only knows nodes announced as rmw_dds_common/ParticipantEntitiesInfo
on ``ros_discovery_info``; these tests pin the wire format (independently of rosbags'
hash, which is wrong for this type) and check that a Cyclone-backend node announces its
name, namespace and endpoint GUIDs, and is re-announced when its endpoints change.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from cyclonedds.core import Policy

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util.runtime import cyclone, discovery_info, typesys
from dualarm_msgs_util.runtime.cyclone import GraphNode, GraphSnapshot

GID_P = bytes(range(16))
GID_R = bytes(range(100, 116))
GID_W1 = bytes(range(200, 216))
GID_W2 = bytes([7] * 16)


def _snapshot() -> GraphSnapshot:
    return GraphSnapshot(GID_P, [
        GraphNode("/", "simulator", [GID_R], [GID_W1, GID_W2]),
        GraphNode("/arm_ns", "ctl", [], [GID_W1]),
    ])


def _cdr_string(out: bytearray, text: str) -> None:
    out += b"\0" * (-(len(out) - 4) & 3)
    raw = text.encode() + b"\0"
    out += struct.pack("<I", len(raw)) + raw


def _cdr_gids(out: bytearray, gids: list[bytes]) -> None:
    out += b"\0" * (-(len(out) - 4) & 3)
    out += struct.pack("<I", len(gids)) + b"".join(gids)


def _expected_bytes(snap: GraphSnapshot) -> bytes:
    """ParticipantEntitiesInfo in XCDR1 LE, written out by hand from the Jazzy .msg files."""
    out = bytearray(b"\x00\x01\x00\x00") + snap.participant_gid  # Gid: char[16]
    out += struct.pack("<I", len(snap.nodes))
    for node in snap.nodes:
        _cdr_string(out, node.namespace)
        _cdr_string(out, node.name)
        _cdr_gids(out, node.reader_gids)
        _cdr_gids(out, node.writer_gids)
    return bytes(out + b"\0" * (-len(out) & 3))


def test_type_is_the_jazzy_definition() -> None:
    """Gid is char[16] in Jazzy (it was 24 bytes before Iron)."""
    fields = dict(typesys.typestore().fielddefs["rmw_dds_common/msg/Gid"][1])
    assert fields["data"][1][1] == 16
    assert typesys.dds_typename(discovery_info.ROS_TYPE) == \
        "rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"


def test_announcement_bytes_match_hand_layout_and_rosbags() -> None:
    snap = _snapshot()
    data = discovery_info.encode(snap)
    assert data == _expected_bytes(snap)
    msg = discovery_info.build_message(snap)
    ref = bytes(typesys.typestore().serialize_cdr(typesys.to_rosbags(msg), discovery_info.ROS_TYPE))
    assert data == ref + b"\0" * (-len(ref) & 3)
    back = typesys.typestore().deserialize_cdr(ref, discovery_info.ROS_TYPE)
    assert bytes(back.gid.data) == GID_P
    assert [n.node_name for n in back.node_entities_info_seq] == ["simulator", "ctl"]
    assert [bytes(g.data) for g in back.node_entities_info_seq[0].writer_gid_seq] == \
        [GID_W1, GID_W2]


def test_type_hash_is_overridden_in_user_data() -> None:
    """rosbags' RIHS01 for this type is wrong; the writer must carry Jazzy's."""
    assert typesys.type_hash(discovery_info.ROS_TYPE) != discovery_info.TYPE_HASH
    qos = discovery_info.writer_qos()
    assert qos[Policy.Userdata].data == f"typehash={discovery_info.TYPE_HASH};".encode()
    assert qos[Policy.Durability] == Policy.Durability.TransientLocal
    assert qos[Policy.History] == Policy.History.KeepLast(1)
    assert discovery_info.participant_qos()[Policy.Userdata].data == b"enclave=/;"


def test_bad_gid_length_is_rejected() -> None:
    with pytest.raises(ValueError):
        discovery_info.encode(GraphSnapshot(b"short"))


# ------------------------------------------------------------------ live, on the Cyclone backend


@pytest.fixture
def listener(runtime: int) -> Iterator[Callable[[Callable[[Any], bool], float], Any]]:
    """A plain (non-builtin) DDS reader on ros_discovery_info in a second participant."""
    if rt.backend_name() != "cyclone":
        pytest.skip("the announcer belongs to the Cyclone backend")
    from cyclonedds.domain import DomainParticipant
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    entities: list[Any] = []
    latest: dict[bytes, Any] = {}

    def wait_for(pred: Callable[[Any], bool], timeout: float = 5.0) -> Any:
        """The latest sample of our participant once it satisfies ``pred``; the reader
        is created on the first call, i.e. after the test's nodes (a late joiner)."""
        if not entities:
            participant = DomainParticipant(runtime)
            cls = typesys.message_class(discovery_info.ROS_TYPE)
            topic = Topic(participant, discovery_info.TOPIC, cls)
            entities[:] = [DataReader(participant, topic, discovery_info.writer_qos()),
                           topic, participant]
        reader = entities[0]
        me = cyclone.context().participant.guid.bytes
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for sample in reader.take(N=32):
                latest[bytes(sample.gid.data)] = sample
            if me in latest and pred(latest[me]):
                return latest[me]
            time.sleep(0.02)
        raise AssertionError(f"no matching announcement; last: {latest.get(me)!r}")

    try:
        yield wait_for
    finally:
        for entity in entities:
            cyclone._dds_delete(entity)


def _node(sample: Any, name: str) -> Any:
    return next((n for n in sample.node_entities_info_seq if n.node_name == name), None)


def _gids(seq: Any) -> set[bytes]:
    return {bytes(g.data) for g in seq}


def test_node_is_announced_with_its_endpoints(listener: Any) -> None:
    String = rt.message_type("std_msgs/msg/String")
    node = rt.create_node("announced", namespace="/dualarm_test")
    pub = node.create_publisher(String, "chatter", rt.QOS_DEFAULT)
    sub = node.create_subscription(String, "heard", lambda m: None, rt.QOS_DEFAULT)

    sample = listener(lambda s: _node(s, "announced") is not None
                      and len(_node(s, "announced").reader_gid_seq) == 1)
    info = _node(sample, "announced")
    assert info.node_namespace == "/dualarm_test"
    assert _gids(info.writer_gid_seq) == {pub._writer.guid.bytes}
    assert _gids(info.reader_gid_seq) == {sub._reader.guid.bytes}
    assert bytes(sample.gid.data) == cyclone.context().participant.guid.bytes

    pub2 = node.create_publisher(String, "chatter2", rt.QOS_DEFAULT)  # re-announced on change
    sample = listener(lambda s: len(_node(s, "announced").writer_gid_seq) == 2)
    assert _gids(_node(sample, "announced").writer_gid_seq) == \
        {pub._writer.guid.bytes, pub2._writer.guid.bytes}

    node.destroy_node()
    listener(lambda s: _node(s, "announced") is None)


def test_late_reader_gets_the_latched_announcement(runtime: int, listener: Any) -> None:
    """Transient-local: a tool started after the node still learns about it."""
    rt.create_node("early_bird")
    time.sleep(0.2)  # the announcement is out before any reader exists
    assert _node(listener(lambda s: _node(s, "early_bird") is not None), "early_bird") is not None
