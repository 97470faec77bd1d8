"""`simulator` node: the dual-arm plant on the graph.

Publishes /clock then /joint_states (q, dq, effort = commanded torque after
saturation) each control period, and the simulator's truth on
/simulator/ground_truth for analysis. Takes named effort commands on
/effort_commands and ros2_control commands on /<arm>_effort_controller/commands,
and fault messages on /scenario/faults.

Modes: `lockstep` advances one period only when the command answering the current
state (same stamp) has arrived; `realtime` runs a drift-free wall-clock loop and
holds the latest command, falling back to the safe torque when the controller
stays silent for `command_timeout_s`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util import topics
from dualarm_msgs_util.config import ConfigError
from dualarm_msgs_util.joint_io import arrays_to_joint_state_bytes
from dualarm_msgs_util.runtime import cdr

from .faults import decode as decode_fault
from .model import build_model, load_description
from .plant import MultiArmPlant
from .scenario import load_timeline
from .simulator import CommandRejected, SimulatorCore
from .study import period_ns_of

MODES = ("lockstep", "realtime")
#: A realtime tick this many periods late resynchronises instead of catching up.
MAX_CATCH_UP_PERIODS = 10
NS = 1_000_000_000


class SimulatorNode:
    """Parameters -> SimulatorCore, topics wired; `node` is the runtime node."""

    def __init__(self, parameter_overrides: dict | None = None,
                 args: Sequence[str] | None = None) -> None:
        node = rt.create_node("simulator", parameter_overrides=parameter_overrides, args=args)
        self.node = node
        p = {name: node.declare_parameter(name, default).value for name, default in (
            ("description_file", "config/dualarm.yaml"),
            ("scenario_file", ""),
            ("mode", "lockstep"),
            ("rate_hz", 100.0),
            ("substep_s", 0.001),
            ("command_timeout_s", 0.1),
            ("safe_damping_nm_s_rad", 5.0),
            ("wait_for_scenario", False),
            ("min_state_subscribers", 1),
            ("stop_after_s", 0.0),
            ("republish_period_s", 0.5),
        )}
        self.params = p
        if p["mode"] not in MODES:
            raise rt.ParameterError(f"simulator: parameter 'mode' must be one of "
                                    f"{', '.join(MODES)}, got {p['mode']!r}")
        for key in ("rate_hz", "substep_s", "command_timeout_s", "republish_period_s"):
            if not p[key] > 0:
                raise rt.ParameterError(f"simulator: parameter '{key}' must be > 0")
        description = load_description(p["description_file"])
        arms = build_model(description, plant=True)
        q0 = np.zeros(arms.nv)
        if p["scenario_file"]:
            timeline = load_timeline(p["scenario_file"], arms.joint_names,
                                     description.arm_names)
            q0 = timeline.reference.evaluate(0.0)[0]
        self.core = SimulatorCore(MultiArmPlant(arms, p["substep_s"]), period_ns_of(p["rate_hz"]),
                                  p["safe_damping_nm_s_rad"], q0)
        self.lockstep = p["mode"] == "lockstep"
        self.arm_joints = {}
        for arm, names in zip(description.arm_names, arms.arm_joint_names, strict=True):
            self.arm_joints[arm] = list(node.declare_parameter(f"joints.{arm}", names).value)

        self._js_type = rt.message_type(topics.JOINT_STATES.ros_type)
        self._clock_type = rt.message_type(topics.CLOCK.ros_type)
        self.pub_clock = node.create_publisher(self._clock_type, topics.CLOCK.name,
                                               topics.CLOCK.qos)
        self.pub_state = node.create_publisher(self._js_type, topics.JOINT_STATES.name,
                                               topics.JOINT_STATES.qos)
        self.pub_truth = node.create_publisher(self._js_type, topics.GROUND_TRUTH.name,
                                               topics.GROUND_TRUTH.qos)
        # raw: the command is read straight from its CDR bytes (the lockstep hot path)
        node.create_subscription(self._js_type, topics.EFFORT_COMMANDS.name, self._on_command,
                                 topics.EFFORT_COMMANDS.qos, raw=True)
        array_type = rt.message_type("std_msgs/msg/Float64MultiArray")
        if not self.lockstep:  # ros2_control commands carry no stamp to lock onto
            for arm in description.arm_names:
                spec = topics.ros2_control_topic(arm)
                node.create_subscription(array_type, spec.name,
                                         lambda msg, a=arm: self._on_arm_command(a, msg),
                                         spec.qos)
        node.create_subscription(rt.message_type(topics.FAULTS.ros_type), topics.FAULTS.name,
                                 self._on_fault, topics.FAULTS.qos)

        self._last_command_wall = None
        self._silent = False
        self._published_ns: int | None = None
        self._rt_origin: float | None = None  # wall time (monotonic) of sim time 0
        self._rt_steps = 0
        self.overruns = 0
        self._last_publish_wall = 0.0
        self.finished = False
        period = 1.0 / p["rate_hz"]
        if self.lockstep:
            node.create_timer(min(p["republish_period_s"], 0.05), self._lockstep_watch)
        else:
            node.create_timer(period, self._realtime_tick)
        node.get_logger().info(
            f"simulating {len(self.core.joint_names)} joints of {', '.join(description.arm_names)}"
            f" in {p['mode']} mode at {p['rate_hz']:g} Hz")

    # -- inputs ------------------------------------------------------------------------------
    def _on_command(self, data: bytes) -> None:
        try:
            names, _, _, effort, stamp, _ = cdr.decode_joint_state_arrays(data)
        except cdr.CdrError as exc:
            self.core.rejected[f"malformed command: {exc}"] += 1
            self._warn_rejected(f"malformed command: {exc}")
            return
        try:
            self.core.offer_command(list(names), effort, stamp)
        except CommandRejected as exc:
            self._warn_rejected(str(exc))
            return
        self._last_command_wall = time.monotonic()
        if self.lockstep and stamp == self._published_ns and not self.finished:
            self._advance()

    def _on_arm_command(self, arm: str, msg) -> None:
        try:
            self.core.offer_arm_command(self.arm_joints[arm], list(msg.data))
        except CommandRejected as exc:
            self._warn_rejected(f"{topics.ros2_control_topic(arm).name}: {exc}")
            return
        self._last_command_wall = time.monotonic()

    def _warn_rejected(self, reason: str) -> None:
        total = sum(self.core.rejected.values())
        self.node.get_logger().warning(f"rejected effort command ({reason}); {total} rejected "
                                       f"so far", throttle_duration_sec=1.0)

    def _on_fault(self, msg) -> None:
        core = self.core
        try:
            fault = decode_fault(msg.data, core.faults, core.joint_names, core.arm_names)
        except ConfigError as exc:
            self.node.get_logger().warning(f"rejected fault message: {exc}")
            return
        core.add_fault(fault)
        self.node.get_logger().info(
            f"fault '{fault.phase or fault.source}' scheduled at t = {fault.onset_s:g} s")

    # -- output ------------------------------------------------------------------------------
    def publish_state(self) -> None:
        core = self.core
        t_ns = core.t_ns
        # ready CDR bytes on both backends: the same bytes as the messages, built faster
        self.pub_clock.publish(cdr.encode_clock_ns(t_ns))
        plant = core.plant
        self.pub_state.publish(arrays_to_joint_state_bytes(
            core.joint_names, plant.q_rad, plant.dq_rad_s, core.reported_effort_nm(), t_ns))
        self._published_ns = t_ns
        self._last_publish_wall = time.monotonic()

    def _publish_truth(self, result) -> None:
        names, values = topics.pack_signal_array(
            {"true_accel": result.true_accel, "direction_gain": result.direction_gain},
            self.core.joint_names)
        self.pub_truth.publish(arrays_to_joint_state_bytes(names, values, stamp_ns=result.t_ns))

    def _done(self) -> bool:
        stop = self.params["stop_after_s"]
        if stop > 0 and self.core.t_s >= stop - 1e-12:
            if not self.finished:
                self.finished = True
                self.node.get_logger().info(f"reached stop_after_s = {stop:g} s")
            return True
        return False

    def _advance(self) -> None:
        result = self.core.step()
        if not self._done():
            self.publish_state()  # first: the controller can work while we write the truth
        self._publish_truth(result)

    # -- timing modes ------------------------------------------------------------------------
    def _lockstep_watch(self) -> None:
        """Publish the first state once the graph is ready; re-send a state nobody answered."""
        if self.finished:
            return
        if self._published_ns is None:
            if self.params["wait_for_scenario"] and not self.core.schedule_complete:
                return
            if self.pub_state.get_subscription_count() < self.params["min_state_subscribers"]:
                return
            self.publish_state()
        elif time.monotonic() - self._last_publish_wall > self.params["republish_period_s"]:
            self.publish_state()

    def _realtime_tick(self) -> None:
        if self.finished:
            return
        now = time.monotonic()
        fresh = (self._last_command_wall is not None
                 and now - self._last_command_wall <= self.params["command_timeout_s"])
        if not fresh and self._last_command_wall is not None and not self._silent:
            self.node.get_logger().warning(
                f"no valid command for {self.params['command_timeout_s']:g} s: applying the "
                f"safe torque (damping {self.params['safe_damping_nm_s_rad']:g} N*m*s/rad)")
        if fresh and self._silent:
            self.node.get_logger().info("commands are back: leaving the safe torque")
        self._silent = not fresh and self._last_command_wall is not None
        # Drift-free: sim time follows the wall clock. A late tick (a busy machine) runs
        # the periods it owes, up to MAX_CATCH_UP_PERIODS; beyond that it resynchronises
        # and says how many periods were lost rather than running ever further behind.
        if self._rt_origin is None:
            self._rt_origin = now - self.core.t_s
        # Rounded: a tick that fires a little early or late still owes exactly one period.
        owed = int(round((now - self._rt_origin) * self.params["rate_hz"])) + 1 - self._rt_steps
        if owed > MAX_CATCH_UP_PERIODS:
            self.overruns += owed - 1
            self.node.get_logger().warning(
                f"realtime overrun: {owed - 1} periods late; resynchronising to the wall clock",
                throttle_duration_sec=1.0)
            self._rt_origin = now - self.core.t_s
            self._rt_steps = int(self.core.t_s * self.params["rate_hz"] + 1e-6)
            owed = 1
        for _ in range(max(owed, 0)):
            result = self.core.step(use_command=fresh)
            self._rt_steps += 1
            self._publish_truth(result)
            if self._done():
                return
            self.publish_state()


def build(parameter_overrides: dict | None = None,
          args: Sequence[str] | None = None) -> SimulatorNode:
    return SimulatorNode(parameter_overrides, args)


def main(args: Sequence[str] | None = None) -> None:
    from dualarm_msgs_util.node_main import run_node

    run_node(lambda: build(), args)


if __name__ == "__main__":
    main()
