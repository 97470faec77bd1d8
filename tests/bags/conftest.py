"""Bag tests: real DDS on 127.0.0.1 (the shared private-domain fixtures), real bags on disk."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util.runtime import typesys

CDR_ALIGN = 4


def cdr(msg: object, ros_type: str) -> bytes:
    """The CDR bytes of a message as they travel (padded to 4 bytes by the DDS writer)."""
    data = bytes(typesys.typestore().serialize_cdr(typesys.to_rosbags(msg, ros_type), ros_type))
    return data + b"\0" * (-len(data) & (CDR_ALIGN - 1))


def joint_state(i: int, names: list[str], period_ns: int) -> object:
    """A JointState stamped i periods into the run, values varying with i."""
    msg = rt.message_type("sensor_msgs/msg/JointState")(
        name=list(names), position=list(np.linspace(0.0, 1.0, len(names)) + 0.01 * i),
        velocity=[0.5 * i] * len(names), effort=[-0.25 * i] * len(names))
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * period_ns, 1_000_000_000)
    return msg


def clock(i: int, period_ns: int) -> object:
    msg = rt.message_type("rosgraph_msgs/msg/Clock")()
    msg.clock.sec, msg.clock.nanosec = divmod(i * period_ns, 1_000_000_000)
    return msg


def wait_for_acks(pub: object, timeout_s: float = 10.0) -> None:
    """Block until every matched reliable reader has the samples (Cyclone backend)."""
    pub._writer.wait_for_acks(int(timeout_s * 1e9))  # type: ignore[attr-defined]


@pytest.fixture(scope="session")
def _study_logs() -> dict:
    return {}


@pytest.fixture
def study_source_bag(_study_logs: dict):
    """make(law, path, steps): a bag of the first `steps` control steps of a headless run."""
    from dualarm_controller.experiment import load_setup, run_controller
    from dualarm_controller.gains import load_controller_config
    from dualarm_msgs_util.bag import study_log_messages, write_messages
    from dualarm_sim.faults import schedule_messages
    from dualarm_sim.model import build_model
    from dualarm_sim.study import period_ns_of

    def make(law: str, path, steps: int):
        setup = load_setup()
        arms = build_model(setup.description)
        config = load_controller_config(None, arms.n_arms, arms.n_joints, law=law)
        if law not in _study_logs:
            _study_logs[law] = run_controller(setup, law, config)
        period_ns = period_ns_of(config.rate_hz)
        faults = schedule_messages(setup.timeline, arms.joint_names, setup.description.arm_names)
        msgs = study_log_messages(_study_logs[law], faults, period_ns, setup.timeline.duration_s)
        return write_messages(path, [m for m in msgs if m[1] < steps * period_ns])

    return make
