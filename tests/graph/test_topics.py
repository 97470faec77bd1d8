"""The topic contract: packed controller internals survive any joint order."""

from __future__ import annotations

import numpy as np

from dualarm_msgs_util import topics


def test_signals_round_trip_by_name_whatever_the_joint_order():
    joints = ["arm1_joint1", "arm1_joint2", "arm2_joint1", "arm2_joint2"]
    signals = {"e": np.array([1.0, 2.0, 3.0, 4.0]), "zeta": np.array([0.1, 0.2, 0.3, 0.4])}
    names, values = topics.pack_signals(signals, joints)
    assert names[:2] == ["e/arm1_joint1", "e/arm1_joint2"]
    order = [3, 0, 2, 1]
    out = topics.unpack_signals([names[i] for i in order] + names[4:],
                                [values[i] for i in order] + values[4:], joints)
    np.testing.assert_array_equal(out["e"], signals["e"])
    np.testing.assert_array_equal(out["zeta"], signals["zeta"])


def test_unknown_joints_are_ignored_and_missing_ones_are_nan():
    out = topics.unpack_signals(["e/a", "e/zzz"], [1.0, 2.0], ["a", "b"])
    assert out["e"][0] == 1.0 and np.isnan(out["e"][1])


def test_every_graph_topic_has_a_ros2_type_and_an_absolute_name():
    for spec in topics.GRAPH_TOPICS:
        assert spec.name.startswith("/") and spec.ros_type.count("/msg/") == 1
    assert topics.ros2_control_topic("arm1").name == "/arm1_effort_controller/commands"


def test_the_whole_schedule_is_a_graph_topic_latched_once():
    """The recorder records GRAPH_TOPICS by default: its bags hold the whole schedule."""
    assert topics.SCHEDULE in topics.GRAPH_TOPICS
    assert topics.SCHEDULE.qos.depth == 1
    assert topics.SCHEDULE.qos.durability == topics.FAULTS.qos.durability
