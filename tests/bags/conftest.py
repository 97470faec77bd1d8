"""Bag tests: real DDS on localhost (the shared private-domain fixtures), real bags on disk."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.duration import Duration
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.stamps import NS_PER_S

CDR_ALIGN = 4


def cdr(msg: object, ros_type: str) -> bytes:
    """The CDR bytes of a message as they travel between processes.

    Fast DDS pads a serialized payload to 4 bytes on the wire (a reader in another
    process gets the padded bytes; one in the same process gets them as published), so
    padded bytes are the fixed point: they arrive identical whatever the path.
    """
    if not isinstance(msg, tp.message_class(ros_type)):
        raise TypeError(f"{type(msg).__name__} is not a {ros_type}")
    data = serialize_message(msg)
    return data + b"\0" * (-len(data) & (CDR_ALIGN - 1))


def joint_state(i: int, names: list[str], period_ns: int) -> JointState:
    """A JointState stamped i periods into the run, values varying with i."""
    msg = JointState(
        name=list(names),
        position=[float(x) for x in np.linspace(0.0, 1.0, len(names)) + 0.01 * i],
        velocity=[0.5 * i] * len(names), effort=[-0.25 * i] * len(names))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * period_ns, NS_PER_S)
    return msg


def clock(i: int, period_ns: int) -> Clock:
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(i * period_ns, NS_PER_S)
    return msg


def wait_for_acks(pub: object, timeout_s: float = 10.0) -> None:
    """Block until every matched reliable reader has the samples."""
    assert pub.wait_for_all_acked(  # type: ignore[attr-defined]
        Duration(nanoseconds=int(timeout_s * NS_PER_S))), "samples not acknowledged in time"


@pytest.fixture(scope="session")
def _study_logs() -> dict:
    return {}


@pytest.fixture
def study_source_bag(_study_logs: dict):
    """make(law, path, steps, drop=()): a bag of the first `steps` control steps of a
    headless run, without the topics in `drop`."""
    from dualarm_msgs_util.bag_writer import write_messages
    from dualarm_msgs_util.stamps import period_ns_of
    from dualarm_study.analysis.bag_export import study_log_messages
    from dualarm_study.experiment import HeadlessRunner
    from dualarm_study.spec import load_spec

    def make(law: str, path, steps: int, drop: tuple = ()):
        spec = load_spec()
        if law not in _study_logs:
            _study_logs[law] = HeadlessRunner().run(spec, law)
        period_ns = period_ns_of(spec.rate_hz)
        msgs = study_log_messages(_study_logs[law], spec)
        return write_messages(path, [m for m in msgs
                                     if m[1] < steps * period_ns and m[0] not in drop])

    return make
