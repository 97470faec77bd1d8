"""Wire format: our CDR bytes equal rosbags' serialize_cdr; DDS names, USER_DATA, XCDR1."""

from __future__ import annotations

import random

import pytest
from cyclonedds.core import Policy
from rt_msggen import rand_string, random_message

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util.runtime import cdr, cyclone, names, typesys

FAST = ["sensor_msgs/msg/JointState", "std_msgs/msg/Float64MultiArray", "rosgraph_msgs/msg/Clock"]
GENERIC = [
    "geometry_msgs/msg/WrenchStamped", "std_msgs/msg/String", "diagnostic_msgs/msg/KeyValue",
    "diagnostic_msgs/msg/DiagnosticStatus", "diagnostic_msgs/msg/DiagnosticArray",
    "sensor_msgs/msg/Image", "geometry_msgs/msg/PoseWithCovarianceStamped",
    "std_msgs/msg/Int8MultiArray", "sensor_msgs/msg/NavSatFix", "std_msgs/msg/Empty",
    "rcl_interfaces/msg/ParameterEvent", "trajectory_msgs/msg/JointTrajectory",
]


def rosbags_bytes(msg: object, ros_name: str) -> bytes:
    return bytes(typesys.typestore().serialize_cdr(typesys.to_rosbags(msg, ros_name), ros_name))


@pytest.mark.parametrize("ros_name", FAST)
def test_fast_codec_matches_rosbags_for_random_messages(ros_name: str) -> None:
    rng = random.Random(ros_name)
    cls = typesys.message_class(ros_name)
    enc, dec = cdr.encoder_for(ros_name), cdr.decoder_for(ros_name)
    assert enc is not None and dec is not None
    for _ in range(300):
        msg = random_message(ros_name, rng)
        ref = rosbags_bytes(msg, ros_name)
        assert enc(msg) == ref
        assert msg.serialize(use_version_2=False) == ref  # generic path agrees too
        assert ref[:4] == b"\x00\x01\x00\x00"
        assert dec(ref, cls) == msg
        assert dec(ref + b"\0" * (-len(ref) & 3), cls) == msg  # writer padding tolerated


def test_joint_state_alignment_edge_cases() -> None:
    """Every frame_id length 0..9 x name counts 0..3 x empty/non-empty arrays."""
    cls = typesys.message_class("sensor_msgs/msg/JointState")
    rng = random.Random(1)
    for flen in range(10):
        for count in range(4):
            for empty in ("position", "velocity", "effort", None):
                msg = cls(name=[rand_string(rng, 7) for _ in range(count)])
                msg.header.frame_id = "f" * flen
                msg.header.stamp.sec, msg.header.stamp.nanosec = -5, 999_999_999
                for fld in ("position", "velocity", "effort"):
                    vals = [rng.uniform(-9, 9) for _ in range(count)]
                    setattr(msg, fld, [] if fld == empty else vals)
                ref = rosbags_bytes(msg, "sensor_msgs/msg/JointState")
                assert cdr.encode_joint_state(msg) == ref
                assert cdr.decode_joint_state(ref, cls) == msg


def test_fast_encoder_accepts_numpy_and_decoder_name_cache_is_safe() -> None:
    import numpy as np

    cls = typesys.message_class("sensor_msgs/msg/JointState")
    a = cls(name=["a", "bb"], position=np.array([1.0, 2.0]), velocity=[3.0, 4.0])
    b = cls(name=["a", "bc"], position=[1.0, 2.0], velocity=[3.0, 4.0])
    ra = cdr.encode_joint_state(a)
    rb = cdr.encode_joint_state(b)
    assert ra == rosbags_bytes(cls(name=["a", "bb"], position=[1.0, 2.0], velocity=[3.0, 4.0]),
                               "sensor_msgs/msg/JointState")
    for _ in range(2):  # second round hits the name cache
        assert cdr.decode_joint_state(ra, cls).name == ["a", "bb"]
        assert cdr.decode_joint_state(rb, cls).name == ["a", "bc"]
    names_out = cdr.decode_joint_state(ra, cls).name
    names_out.append("mutated")
    assert cdr.decode_joint_state(ra, cls).name == ["a", "bb"]


def test_fast_decoder_rejects_truncated_and_big_endian_data() -> None:
    cls = typesys.message_class("sensor_msgs/msg/JointState")
    ref = cdr.encode_joint_state(cls(name=["a"], position=[1.0]))
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(ref[:-3], cls)
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(b"\x00\x00\x00\x00" + ref[4:], cls)


@pytest.mark.parametrize("ros_name", GENERIC)
def test_generic_path_matches_rosbags(ros_name: str) -> None:
    rng = random.Random(ros_name)
    cls = typesys.message_class(ros_name)
    for _ in range(40):
        msg = random_message(ros_name, rng)
        ref = rosbags_bytes(msg, ros_name)
        assert msg.serialize(use_version_2=False) == ref
        back = typesys.from_rosbags(typesys.typestore().deserialize_cdr(ref, ros_name))
        assert back.serialize(use_version_2=False) == ref
        assert cls.deserialize(ref).serialize(use_version_2=False) == ref


def test_every_jazzy_type_generates_and_defaults_match_rosbags() -> None:
    store = typesys.typestore()
    for ros_name in store.fielddefs:
        msg = typesys.message_class(ros_name)()
        assert msg.serialize(use_version_2=False) == rosbags_bytes(msg, ros_name), ros_name


def test_message_classes_look_like_rclpy_ones() -> None:
    js_cls = rt.message_type("sensor_msgs/msg/JointState")
    assert js_cls is typesys.message_class("sensor_msgs/JointState")
    msg = js_cls(name=["j1"], position=[0.5])
    msg.header.stamp.sec = 3
    assert (msg.header.stamp.sec, msg.name, list(msg.position), msg.velocity) == (3, ["j1"],
                                                                                 [0.5], [])
    fma = rt.message_type("std_msgs/msg/Float64MultiArray")()
    fma.layout.dim.append(rt.message_type("std_msgs/msg/MultiArrayDimension")(label="x", size=1))
    assert fma.layout.data_offset == 0
    status = rt.message_type("diagnostic_msgs/msg/DiagnosticStatus")
    assert (status.OK, status.ERROR) == (0, 2)
    assert typesys.ros_typename(msg) == "sensor_msgs/msg/JointState"
    with pytest.raises(KeyError):
        rt.message_type("nope_msgs/msg/Nothing")


def test_dds_type_and_topic_names(executor: rt.Executor) -> None:
    node = rt.create_node("talker", namespace="/arm1")
    js_cls = rt.message_type("sensor_msgs/msg/JointState")
    cases = {"/joint_states": "rt/joint_states", "commands": "rt/arm1/commands",
             "~/state": "rt/arm1/talker/state"}
    for topic, dds in cases.items():
        pub = node.create_publisher(js_cls, topic, rt.QOS_DEFAULT)
        assert pub._writer.topic.name == dds
        assert pub._writer.topic.typename == "sensor_msgs::msg::dds_::JointState_"
    clock = node.create_publisher(rt.message_type("rosgraph_msgs/msg/Clock"), "/clock", 1)
    assert clock._writer.topic.typename == "rosgraph_msgs::msg::dds_::Clock_"
    assert names.resolve("{node}/x", "n", "/a") == "/a/n/x"
    with pytest.raises(ValueError):
        names.resolve("bad//name", "n", "/")


def test_user_data_typehash_and_xcdr1_on_the_wire(executor: rt.Executor) -> None:
    js_cls = rt.message_type("sensor_msgs/msg/JointState")
    pub_node, sub_node = rt.create_node("p"), rt.create_node("s")
    raw: list[bytes] = []
    sub = sub_node.create_subscription(js_cls, "/joint_states", raw.append, rt.QOS_DEFAULT,
                                       raw=True)
    pub = pub_node.create_publisher(js_cls, "/joint_states", rt.QOS_DEFAULT)
    expected = b"typehash=RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e;"
    for ent in (pub._writer, sub._reader):
        assert ent.get_qos()[Policy.Userdata].data == expected
    executor.add_node(pub_node)
    executor.add_node(sub_node)
    assert executor.spin_until(lambda: sub.get_publisher_count() == 1, 10)
    handle = sub._reader.get_matched_publications()[0]
    seen = sub._reader.get_matched_publication_data(handle)
    assert seen.qos[Policy.Userdata].data == expected  # as discovery carries it
    assert seen.type_name == "sensor_msgs::msg::dds_::JointState_"
    assert seen.topic_name == "rt/joint_states"
    pub.publish(js_cls(name=["a"], position=[1.0]))
    assert executor.spin_until(lambda: raw, 10)
    assert raw[0][:4] == b"\x00\x01\x00\x00"
    for ros_name in ("std_msgs/msg/Float64MultiArray", "rosgraph_msgs/msg/Clock",
                     "std_msgs/msg/Header", "rcl_interfaces/msg/ParameterEvent"):
        assert typesys.type_hash(ros_name).startswith("RIHS01_")


def test_discovery_config_is_localhost_unless_opted_in(monkeypatch: pytest.MonkeyPatch) -> None:
    xml = cyclone.discovery_config()
    assert xml is not None
    assert '<NetworkInterface address="127.0.0.1"/>' in xml
    assert "<AllowMulticast>false</AllowMulticast>" in xml
    assert '<Peer address="127.0.0.1"/>' in xml
    assert "<MaxAutoParticipantIndex>31</MaxAutoParticipantIndex>" in xml
    monkeypatch.setenv("DUALARM_DISCOVERY", "subnet")
    assert "127.0.0.1" not in (cyclone.discovery_config() or "")
    with pytest.raises(ValueError):
        cyclone.discovery_config("everywhere")
