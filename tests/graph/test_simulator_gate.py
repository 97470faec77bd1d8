"""The simulator node's command gate on real DDS (#11 items 5, 7, 8): a flood of bad
input gives at most one line per reason per second with counts, realtime refuses stale
and future stamps, and a silent controller leaves the arm held where it stopped, with
/joint_states reporting the torque really applied."""

from __future__ import annotations

import re
import time
from collections.abc import Callable

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterEvent, ParameterType, ParameterValue
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from dualarm_msgs_util import topics
from dualarm_msgs_util.joint_io import joint_state_to_arrays
from dualarm_msgs_util.node_main import NodeConfigError, spin_until
from dualarm_msgs_util.stamps import NS_PER_S
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.node_processes import overrides, params_file_args

from ..conftest import ROBOT_FILES, STUDY_FILES
from .probe import JOINTS, Probe

HOLD_TOLERANCE_RAD = np.deg2rad(2.0)
COUNTS = re.compile(r"\[(\d+) since the last report, (\d+) in total\]$")
#: Each reason the flood provokes, and the text its log lines carry.
REASONS = {
    "/effort_commands unknown joint": "rejected effort command (unknown joints",
    "/effort_commands missing joint": "rejected effort command (missing joints",
    "/effort_commands duplicate joint": "rejected effort command (a joint is named twice",
    "/effort_commands length": "joint names but",
    "/effort_commands non-finite": "rejected effort command (non-finite effort",
    "/effort_commands stale stamp": "rejected effort command (stale stamp",
    "/effort_commands future stamp": "rejected effort command (future stamp",
    "/arm1_effort_controller/commands length": "(/arm1_effort_controller/commands: 2 values",
    "rejected fault message (shape)": "rejected fault message: /scenario/faults: no parameters",
}


#: A fault message that names no fault parameter (refused, as any bad one).
BAD_FAULT = ParameterEvent(node="/flood")


class GateProbe(Probe):
    """The Probe, keeping whole states and the simulator's log lines with their stamps."""

    def __init__(self) -> None:
        super().__init__()
        self.full: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        self.stamped_log: list[tuple[float, str]] = []
        arm1 = topics.ros2_control_topic("arm1")
        self.arm1 = self.create_publisher(Float64MultiArray, arm1.name, arm1.qos)
        self.faults = self.create_publisher(ParameterEvent, topics.FAULTS.name,
                                            topics.FAULTS.qos)

    def _on_state(self, msg: JointState) -> None:
        q, dq, effort, stamp = joint_state_to_arrays(msg, JOINTS, require=("effort",))
        self.states.append((stamp, dq))
        self.full.append((stamp, q, dq, effort))

    def _on_log(self, msg) -> None:
        super()._on_log(msg)
        if msg.name == "simulator":
            self.stamped_log.append((msg.stamp.sec + msg.stamp.nanosec * 1e-9, msg.msg))

    def reported(self, needle: str) -> list[tuple[float, int, int]]:
        """(stamp, count since the last line, total) of each throttled line with `needle`."""
        out = []
        for stamp_s, line in self.stamped_log:
            match = COUNTS.search(line)
            if needle in line and match:
                out.append((stamp_s, int(match[1]), int(match[2])))
        return out


@pytest.fixture()
def gate(spin_nodes) -> Callable[..., tuple[SimulatorNode, GateProbe]]:
    """Start a realtime simulator at the study's start pose and a GateProbe."""

    def start(**params) -> tuple[SimulatorNode, GateProbe]:
        sim = SimulatorNode(cli_args=params_file_args(*STUDY_FILES),
                            parameter_overrides=overrides({"mode": "realtime", **params}))
        probe = GateProbe()
        spin_nodes(sim, probe)
        return sim, probe

    return start


def test_a_flood_of_bad_input_logs_at_most_one_line_per_reason_per_second(executor, gate):
    sim, probe = gate()
    assert spin_until(executor, lambda: len(probe.full) > 30, 20.0)  # sim time > 0.3 s
    zeros = [0.0] * 6
    sent = 0
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        now_ns = probe.full[-1][0]
        probe.send(JOINTS[:5] + ["arm3_joint1"], zeros, now_ns)
        probe.send(JOINTS[:5], zeros[:5], now_ns)
        probe.send(JOINTS[:5] + JOINTS[:1], zeros, now_ns)
        probe.send(JOINTS, zeros[:5], now_ns)
        probe.send(JOINTS, [float("nan")] + zeros[1:], now_ns)
        probe.send(JOINTS, zeros, now_ns - NS_PER_S // 5)             # 0.2 s old
        probe.send(JOINTS, zeros, now_ns + 2 * 10**9 * NS_PER_S)      # 2e9 s ahead
        probe.arm1.publish(Float64MultiArray(data=[1.0, 2.0]))
        probe.faults.publish(BAD_FAULT)
        sent += 9
        executor.spin_once(timeout_sec=0.0)

    def all_reported() -> bool:  # every occurrence is in some line (the flush ran)
        return all(probe.reported(needle)
                   and probe.reported(needle)[-1][2] == sim.reasons.total(key)
                   for key, needle in REASONS.items())

    assert spin_until(executor, all_reported, 10.0), (
        {key: sim.reasons.total(key) for key in REASONS}, probe.log[-20:])
    lines_written = 0
    for key, needle in REASONS.items():
        lines = probe.reported(needle)
        lines_written += len(lines)
        assert lines, key
        # One line per reason per second, however long the node takes to drain the flood
        # (a loaded 2-core machine takes seconds after the 1 s of sending).
        gaps = np.diff([stamp for stamp, _, _ in lines])
        assert np.all(gaps >= 0.95), (key, gaps)
        assert sum(n for _, n, _ in lines) == lines[-1][2], (key, lines)  # nothing lost
    for kind in ("unknown joint", "missing joint", "duplicate joint", "length",
                 "non-finite", "stale stamp", "future stamp"):
        logged = [sim.reasons.total(key) for key in REASONS if key.endswith(" " + kind)]
        assert sim.core.rejected[kind] == sum(logged) and all(logged), kind
    received = sum(sim.reasons.total(key) for key in REASONS)
    assert sent >= received > 20 * lines_written, (sent, received, lines_written)


def _fault(name: str, value: ParameterValue, sec: int = 0) -> ParameterEvent:
    msg = ParameterEvent(node="/flood", changed_parameters=[ParameterMsg(name=name, value=value)])
    msg.stamp.sec = sec
    return msg


_DOUBLE = ParameterType.PARAMETER_DOUBLE
#: One bad fault message of each kind of refusal, and the text of its lines.
BAD_FAULTS = {
    "stamp": (_fault("direction.arm1_joint1", ParameterValue(type=_DOUBLE, double_value=-1.0),
                     sec=-1), "stamp: expected a sim time >= 0"),
    "shape": (BAD_FAULT, "no parameters"),
    "size": (_fault("wrench.arm1.force_n", ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[0.0] * 4)),
        "wrench.arm1.force_n: expected 3 numbers, got 4"),
    "unknown parameter": (_fault("gain.arm1_joint1", ParameterValue(type=_DOUBLE)),
                          "gain.arm1_joint1: unknown fault parameter"),
    "type": (_fault("direction.arm1_joint1", ParameterValue(
        type=ParameterType.PARAMETER_INTEGER, integer_value=-1)), "expected a double"),
    "schedule fields": (_fault("schedule.index", ParameterValue(
        type=ParameterType.PARAMETER_INTEGER)), "schedule.index and schedule.count go"),
    "value": (_fault("direction.arm1_joint1", ParameterValue(type=_DOUBLE,
                                                             double_value=float("nan"))),
              "direction.arm1_joint1: must be finite"),
}


def test_each_kind_of_bad_fault_message_has_lines_of_its_own(executor, gate):
    """All bad fault messages shared one throttle key: the line of one reason stood for
    every other, whose texts were never seen."""
    sim, probe = gate()
    assert spin_until(executor, lambda: probe.full, 20.0)
    rounds = 20
    for _ in range(rounds):
        for msg, _ in BAD_FAULTS.values():
            probe.faults.publish(msg)
        executor.spin_once(timeout_sec=0.0)

    def seen(kind: str) -> bool:  # a line of its own, and every occurrence counted
        lines = [line for _, line in probe.stamped_log if BAD_FAULTS[kind][1] in line
                 and line.startswith("rejected fault message: /scenario/faults: ")]
        key = f"rejected fault message ({kind})"
        return bool(lines) and probe.reported(BAD_FAULTS[kind][1])[-1][2] == (
            sim.reasons.total(key)) > 0

    assert spin_until(executor, lambda: all(seen(kind) for kind in BAD_FAULTS), 10.0), (
        {kind: sim.reasons.total(f"rejected fault message ({kind})") for kind in BAD_FAULTS},
        probe.log[-20:])
    assert sim.core.faults_before(float("inf")) is sim.core.faults  # none was taken


def test_realtime_refuses_stale_and_future_commands_and_applies_fresh_ones(executor, gate):
    sim, probe = gate()
    assert spin_until(executor, lambda: len(probe.full) > 30, 20.0)
    now_ns = probe.full[-1][0]
    probe.send(JOINTS, [50.0] * 6, now_ns - NS_PER_S // 5)            # 0.2 s old
    probe.send(JOINTS, [60.0] * 6, 2 * 10**9 * NS_PER_S)              # 2e9 s
    assert spin_until(executor, lambda: sim.core.rejected == {"stale stamp": 1,
                                                              "future stamp": 1}, 10.0)
    assert spin_until(executor, lambda: probe.logged("(stale stamp")
                      and probe.logged("(future stamp"), 10.0), probe.log
    fresh = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    probe.send(JOINTS, fresh, probe.full[-1][0])
    assert spin_until(executor, lambda: any(np.array_equal(effort, fresh)
                                            for *_, effort in probe.full), 10.0)
    assert not any(np.any(effort >= 50.0) for *_, effort in probe.full)
    assert sum(sim.core.rejected.values()) == 2


def test_a_silent_controller_leaves_the_arm_held_where_it_stopped(executor, gate):
    """The controller answers for 0.3 s with torques that let the arm fall, then goes
    silent (like SIGSTOP): the arm stops on the hold ramp and stays within 2 deg of where
    it stopped, and /joint_states reports the holding torque, not the last command."""
    sim, probe = gate(command_timeout_s=0.1)
    assert spin_until(executor, lambda: len(probe.full) > 5, 20.0)
    command = [3.0, 0.0, 0.0, -3.0, 0.0, 0.0]
    deadline = time.monotonic() + 0.3
    while time.monotonic() < deadline:
        probe.send(JOINTS, command, probe.full[-1][0])
        executor.spin_once(0.01)
    assert spin_until(executor, lambda: sim._silent and sim.core.safe.engaged, 5.0)
    safe = sim.core.safe
    engaged_s, stop_s, stop = safe.engaged_at_s, safe.stop_time_s(), safe.stop_position_rad
    end_ns = int((stop_s + 3.0) * NS_PER_S)
    assert spin_until(executor, lambda: probe.full[-1][0] >= end_ns, 30.0)
    assert sim.core.safe.engaged_at_s == engaged_s  # never released: no command came
    assert probe.logged("applying the safe torque (hold:"), probe.log

    moving = [dq for t, _, dq, _ in probe.full if abs(t - engaged_s * NS_PER_S) < 1000]
    assert np.max(np.abs(moving[0])) > 1.0  # the arm was moving when the hold engaged
    held = [(t, q) for t, q, _, _ in probe.full if stop_s * NS_PER_S <= t <= end_ns]
    assert len(held) >= 250
    for t, q in held:
        drift = np.abs(q - stop)
        assert np.all(drift < HOLD_TOLERANCE_RAD), (t, np.rad2deg(drift))

    # effort of the state at t_k is the torque applied over [t_k-1, t_k]
    period_ns = sim.core.period_ns
    applied = []
    checked = 0
    for (t0, q0, dq0, _), (t1, _, _, effort) in zip(probe.full[:-1], probe.full[1:],
                                                     strict=True):
        if t1 - t0 != period_ns:
            continue
        if t0 >= engaged_s * NS_PER_S:
            expected = sim.core.plant.saturate(safe.torque_nm(q0, dq0, t0 / NS_PER_S))
            np.testing.assert_allclose(effort, expected, atol=1e-9)
            checked += 1
        elif np.array_equal(effort, command):
            applied.append(t1)
    assert checked >= 250 and applied  # the command was reported while it was applied


def test_gate_parameters_are_tunable_and_checked(executor, gate):
    """(Their defaults are the schema's, dualarm_sim.settings; config/simulator.yaml lists
    only what differs: tests/study/test_one_owner.py.)"""
    sim, probe = gate()
    client = AsyncParameterClient(probe, "/simulator")
    assert spin_until(executor, client.services_are_ready, 10.0)

    def set_one(name: str, value) -> tuple[bool, str]:
        future = client.set_parameters([Parameter(name, value=value)])
        assert spin_until(executor, future.done, 10.0)
        (result,) = future.result().results
        return result.successful, result.reason

    ok, reason = set_one("safe_action", "float")
    assert not ok and "safe_action must be one of hold, brake, zero" in reason
    ok, reason = set_one("hold_kp_nm_rad", float("inf"))
    assert not ok and "hold_kp_nm_rad" in reason
    assert sim.core.safe.settings.safe_action == "hold"
    assert set_one("safe_action", "brake")[0] and set_one("max_command_age_s", 0.2)[0]
    assert sim.core.safe.settings.safe_action == "brake"
    assert sim.core.max_command_age_ns == 200_000_000


def test_an_unknown_safe_action_stops_the_node_at_start(ros_domain):
    with pytest.raises(NodeConfigError,
                       match="simulator: parameter safe_action: must be one of hold, brake, zero"):
        SimulatorNode(cli_args=params_file_args(*ROBOT_FILES),
                      parameter_overrides=overrides({"safe_action": "float"}))
