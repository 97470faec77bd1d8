"""joint_io: JointState <-> numpy by name, with clear errors."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from dualarm_msgs_util.joint_io import (
    JointNameError,
    all_finite,
    arrays_to_joint_state,
    joint_state_to_arrays,
)

NAMES = [f"arm1_joint{i}" for i in range(1, 4)] + [f"arm2_joint{i}" for i in range(1, 4)]
JS = JointState


def _msg(order: list[int], q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> object:
    msg = JS(name=[NAMES[i] for i in order], position=[q[i] for i in order],
             velocity=[dq[i] for i in order], effort=[tau[i] for i in order])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345
    return msg


def test_shuffled_message_order_maps_by_name() -> None:
    rng = random.Random(3)
    q, dq, tau = np.arange(6) * 0.1, np.arange(6) * -1.0, np.arange(6) + 10.0
    for _ in range(20):
        order = list(range(6))
        rng.shuffle(order)
        gq, gdq, gtau, stamp = joint_state_to_arrays(_msg(order, q, dq, tau), NAMES)
        np.testing.assert_array_equal(gq, q)
        np.testing.assert_array_equal(gdq, dq)
        np.testing.assert_array_equal(gtau, tau)
        assert stamp == 12 * 10**9 + 345


def test_round_trip_and_empty_effort() -> None:
    q = np.linspace(-1, 1, 6)
    msg = arrays_to_joint_state(JS, NAMES, q, np.ones(6), None, stamp_ns=3_000_000_001)
    assert len(msg.effort) == 0 and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (3, 1)
    gq, gdq, gtau, stamp = joint_state_to_arrays(msg, list(reversed(NAMES)))
    np.testing.assert_array_equal(gq, q[::-1])
    np.testing.assert_array_equal(gtau, np.zeros(6))
    assert stamp == 3_000_000_001
    wire = serialize_message(msg)
    assert deserialize_message(wire, JS) == msg


def test_missing_and_unknown_names_are_named() -> None:
    z = np.zeros(6)
    msg = _msg([0, 1, 2, 3, 4, 5], z, z, z)
    msg.name[5] = "gripper"
    with pytest.raises(JointNameError, match=r"missing joints \['arm2_joint3'\].*"
                                             r"unknown joints \['gripper'\]"):
        joint_state_to_arrays(msg, NAMES)
    extra = _msg([0, 1, 2, 3, 4, 5], z, z, z)
    extra.name.append("gripper")
    for field in ("position", "velocity", "effort"):
        getattr(extra, field).append(0.0)
    with pytest.raises(JointNameError, match="unknown joints"):
        joint_state_to_arrays(extra, NAMES)
    assert joint_state_to_arrays(extra, NAMES, allow_extra=True)[0].shape == (6,)
    dup = _msg([0, 0, 2, 3, 4, 5], z, z, z)
    with pytest.raises(JointNameError, match="twice"):
        joint_state_to_arrays(dup, NAMES)


def test_wrong_lengths_and_non_finite_values() -> None:
    z = np.zeros(6)
    short = _msg(list(range(6)), z, z, z)
    short.velocity = [0.0] * 5
    with pytest.raises(JointNameError, match="velocity has 5 values for 6 names"):
        joint_state_to_arrays(short, NAMES)
    no_vel = _msg(list(range(6)), z, z, z)
    no_vel.velocity = []
    with pytest.raises(JointNameError, match="velocity"):
        joint_state_to_arrays(no_vel, NAMES)
    for bad in (math.nan, math.inf, -math.inf):
        msg = _msg(list(range(6)), z, z, z)
        msg.position[2] = bad
        with pytest.raises(JointNameError, match=r"position is not finite for joints "
                                                 r"\['arm1_joint3'\]"):
            joint_state_to_arrays(msg, NAMES)
    with pytest.raises(JointNameError, match="q has 5 values"):
        arrays_to_joint_state(JS, NAMES, np.zeros(5))
    with pytest.raises(JointNameError, match="non-finite"):
        arrays_to_joint_state(JS, NAMES, np.full(6, np.nan))


@pytest.mark.parametrize(("values", "finite"), [
    ([], True), ([0.0, -1.5, 2.0], True), ([1e200, -1e300], True),
    ([1.0, float("nan")], False), ([float("inf"), 0.0], False), ([1e200, float("-inf")], False)])
def test_all_finite_is_numpys_test(values, finite):
    arr = np.array(values, dtype=np.float64)
    assert all_finite(arr) is finite is bool(np.all(np.isfinite(arr)))
