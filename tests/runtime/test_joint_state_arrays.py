"""The array fast path for JointState (hot loop) equals the message path byte for byte."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_msgs_util.joint_io import (
    JointNameError,
    arrays_to_joint_state,
    arrays_to_joint_state_bytes,
    joint_state_bytes_to_arrays,
    joint_state_to_arrays,
)
from dualarm_msgs_util.runtime import cdr, typesys

JS = typesys.message_class("sensor_msgs/msg/JointState")
NAMES = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]


@pytest.mark.parametrize("trial", range(40))
def test_bytes_path_matches_message_path(trial: int) -> None:
    rng = np.random.default_rng(trial)
    names = NAMES if trial % 3 else [f"s{i}/{n}" for i in range(trial % 7 + 1) for n in NAMES]
    n = len(names)
    q = rng.normal(size=n)
    dq = rng.normal(size=n) if trial % 2 else None
    effort = rng.normal(size=n) if trial % 4 else None
    stamp = int(rng.integers(0, 10**12))
    frame = "" if trial % 5 else "world"
    msg = arrays_to_joint_state(JS, names, q, dq, effort, stamp, frame)
    data = arrays_to_joint_state_bytes(names, q, dq, effort, stamp, frame)
    assert data == cdr.encode_joint_state(msg)
    want = list(reversed(names))
    ref = joint_state_to_arrays(msg, want, require=("position",))
    got = joint_state_bytes_to_arrays(data + b"\0" * (-len(data) & 3), want,
                                      require=("position",))
    for a, b in zip(ref[:3], got[:3], strict=True):
        assert a.tobytes() == b.tobytes()
    assert ref[3] == got[3] == stamp
    names_, pos, vel, eff, stamp_, frame_ = cdr.decode_joint_state_arrays(data)
    assert (list(names_), pos.tolist(), stamp_, frame_) == (names, msg.position, stamp, frame)
    assert vel.tolist() == msg.velocity and eff.tolist() == msg.effort


def test_bytes_path_checks_like_message_path() -> None:
    data = arrays_to_joint_state_bytes(NAMES, np.zeros(6), np.zeros(6))
    with pytest.raises(JointNameError, match="missing joints"):
        joint_state_bytes_to_arrays(data, [*NAMES, "extra"])
    with pytest.raises(JointNameError, match="unknown joints"):
        joint_state_bytes_to_arrays(data, NAMES[:5])
    with pytest.raises(JointNameError, match="not finite"):
        joint_state_bytes_to_arrays(_with_nan(), NAMES)
    with pytest.raises(JointNameError, match="non-finite"):
        arrays_to_joint_state_bytes(NAMES, [np.inf, 0, 0, 0, 0, 0])
    with pytest.raises(JointNameError, match="twice"):
        arrays_to_joint_state_bytes([*NAMES[:5], NAMES[0]], np.zeros(6))
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state_arrays(data[:-9])
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state_arrays(b"\x00\x00\x00\x00" + data[4:])


def _with_nan() -> bytes:
    """A JointState whose third position is NaN (the message path would carry it too)."""
    msg = JS()
    msg.name = list(NAMES)
    msg.position = [0.0, 0.0, float("nan"), 0.0, 0.0, 0.0]
    msg.velocity = [0.0] * 6
    return cdr.encode_joint_state(msg)


def test_clock_ns_round_trip() -> None:
    clock = typesys.message_class("rosgraph_msgs/msg/Clock")()
    clock.clock.sec, clock.clock.nanosec = 12, 340_000_000
    assert cdr.encode_clock_ns(12_340_000_000) == cdr.encode_clock(clock)
    assert cdr.decode_clock_ns(cdr.encode_clock(clock)) == 12_340_000_000
