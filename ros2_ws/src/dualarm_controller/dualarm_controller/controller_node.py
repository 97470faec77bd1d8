"""`controller` node: a control law on /joint_states, answering with effort commands.

Publishes, for every joint state, the named command on /effort_commands (stamped
with the state it answers), the ros2_control arrays on
/<arm>_effort_controller/commands (joint order from the `joints.<arm>` parameter)
and the law's internals on /controller/internals. It sees only what a real
controller has: measured q and dq, its own commands and the nominal model.

Its rate is `rate_hz` (the `/**` key of the controller file, passed down to every node);
states whose stamps are not one period apart are answered, with a throttled warning.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence

from rclpy.clock import Clock as RosClock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from dualarm_msgs_util import topics
from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    DEFAULT_DESCRIPTION_FILE,
    DEFAULT_SCENARIO_FILE,
    MAX_RATE_HZ,
    MIN_RATE_HZ,
    control_rate_hz,
)
from dualarm_msgs_util.joint_io import (
    JointNameError,
    arrays_to_joint_state,
    joint_state_to_arrays,
)
from dualarm_msgs_util.log_throttle import Report, ThrottledReasons
from dualarm_msgs_util.node_main import NodeConfigError, run_node
from dualarm_msgs_util.parameters import declare
from dualarm_msgs_util.stamps import NS_PER_S, period_ns_of
from dualarm_sim.model import build_model, load_description
from dualarm_sim.scenario import load_timeline

from .controller import ControllerCore
from .gains import load_controller_config
from .laws import LAWS, make_law

#: How often held-back counts of throttled warnings are looked at (wall s).
LOG_FLUSH_PERIOD_S = 0.25
#: The reason key of the off-period warning (one line per second at most).
OFF_PERIOD = "off-period states"


class ControllerNode(Node):
    """Parameters -> law and ControllerCore; one command per joint state."""

    def __init__(self, **kwargs) -> None:
        super().__init__("controller", **kwargs)
        p = {
            "law": declare(self, "law", "", f"control law ({', '.join(LAWS)}; '' : the "
                           "controller file's)", read_only=True),
            "gain_set": declare(self, "gain_set", "", "gain set of the controller file "
                                "('' : its default)", read_only=True),
            "direction_mode": declare(self, "direction_mode", "", "robust | paper "
                                      "('' : the controller file's)", read_only=True),
            "controller_file": declare(self, "controller_file", DEFAULT_CONTROLLER_FILE,
                                       "controller parameters: law, gain sets, the /** rate_hz",
                                       read_only=True),
            "description_file": declare(self, "description_file", DEFAULT_DESCRIPTION_FILE,
                                        "dual-arm description (the nominal model)",
                                        read_only=True),
            "scenario_file": declare(self, "scenario_file", DEFAULT_SCENARIO_FILE,
                                     "scenario file: the reference trajectory", read_only=True),
            "publish_ros2_control": declare(self, "publish_ros2_control", True,
                                            "also publish /<arm>_effort_controller/commands",
                                            read_only=True),
            "min_command_subscribers": declare(self, "min_command_subscribers", 0,
                                               "lockstep: answer states only once "
                                               "/effort_commands has this many readers (the "
                                               "simulator re-sends a state nobody answered)",
                                               read_only=True, low=0),
        }
        p["rate_hz"] = declare(self, "rate_hz", control_rate_hz(p["controller_file"]),
                               "control rate (Hz): the law's period, and the spacing the "
                               "stamps of the joint states should have (default: the "
                               "controller file's /** rate_hz)", read_only=True,
                               low=MIN_RATE_HZ, high=MAX_RATE_HZ)
        if p["law"] and p["law"] not in LAWS:
            raise NodeConfigError(f"controller: parameter 'law' must be one of "
                                  f"{', '.join(LAWS)}, got {p['law']!r}")
        description = load_description(p["description_file"])
        arms = build_model(description)
        config = load_controller_config(p["controller_file"], arms.n_arms, arms.n_joints,
                                        gain_set=p["gain_set"] or None, law=p["law"] or None,
                                        direction_mode=p["direction_mode"] or None)
        config = dataclasses.replace(config, rate_hz=p["rate_hz"])
        if config.law not in LAWS:
            raise NodeConfigError(f"controller: law {config.law!r} from "
                                  f"{config.source} is not one of {', '.join(LAWS)}")
        timeline = load_timeline(p["scenario_file"], arms.joint_names, description.arm_names)
        self.law = make_law(config.law, arms, config.gains, config.dt_s)
        self.core = ControllerCore(self.law, timeline.reference, period_ns_of(config.rate_hz))
        self.reasons = ThrottledReasons()
        self.create_timer(LOG_FLUSH_PERIOD_S, self._flush_log,
                          clock=RosClock(clock_type=ClockType.STEADY_TIME))
        self.joint_names = arms.joint_names
        self.arm_joints = {
            arm: list(declare(self, f"joints.{arm}", names,
                              f"ros2_control joint order of {arm}'s commands", read_only=True))
            for arm, names in zip(description.arm_names, arms.arm_joint_names, strict=True)}
        self.rejected = 0
        self.min_command_subscribers = p["min_command_subscribers"]
        self._readers_ready = self.min_command_subscribers == 0

        self.pub_cmd = self.create_publisher(JointState, topics.EFFORT_COMMANDS.name,
                                             topics.EFFORT_COMMANDS.qos)
        self.pub_internals = self.create_publisher(JointState, topics.CONTROLLER_INTERNALS.name,
                                                   topics.CONTROLLER_INTERNALS.qos)
        self.pub_arms = {}
        if p["publish_ros2_control"]:
            for arm in description.arm_names:
                spec = topics.ros2_control_topic(arm)
                self.pub_arms[arm] = self.create_publisher(Float64MultiArray, spec.name,
                                                           spec.qos)
        self.pub_events = self.create_publisher(String, topics.STUDY_EVENTS.name,
                                                topics.STUDY_EVENTS.qos)
        self.pub_info = self.create_publisher(String, topics.CONTROLLER_INFO.name,
                                              topics.CONTROLLER_INFO.qos)
        self.pub_info.publish(String(data=json.dumps({
            "law": config.law, "gain_set": config.gain_set, "rate_hz": config.rate_hz,
            "joints": self.joint_names, "n_arms": arms.n_arms,
            "arms": description.arm_names,
            "signals": list(self.law.internal_names) + ["q_d"]})))
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        self.create_subscription(JointState, topics.JOINT_STATES.name, self._on_state,
                                 topics.JOINT_STATES.qos)
        self.get_logger().info(f"law '{config.law}' (gains '{config.gain_set}') on "
                               f"{len(self.joint_names)} joints at {config.rate_hz:g} Hz")

    def _on_state(self, msg: JointState) -> None:
        if not self._readers_ready and not self._readers_matched():
            return  # an answer now could miss a reader; the simulator sends the state again
        try:
            q, dq, _, stamp_ns = joint_state_to_arrays(msg, self.joint_names)
        except JointNameError as exc:
            self.rejected += 1
            self.get_logger().warning(f"ignored joint state: {exc}",
                                           throttle_duration_sec=1.0)
            return
        out = self.core.on_state(q, dq, stamp_ns)
        if out.off_period_ns is not None:
            self._warn_off_period(out.off_period_ns)
        self.pub_cmd.publish(arrays_to_joint_state(JointState, self.joint_names, None, None,
                                                   out.torque_nm, stamp_ns))
        for arm, pub in self.pub_arms.items():
            pub.publish(Float64MultiArray(data=[float(out.torque_nm[self._index[j]])
                                                for j in self.arm_joints[arm]]))
        if out.repeated:
            return
        names, values = topics.pack_signal_array(out.signals, self.joint_names)
        self.pub_internals.publish(arrays_to_joint_state(JointState, names, values,
                                                         stamp_ns=stamp_ns))
        failure = self.core.new_failure()
        if failure is not None:
            t_s = stamp_ns / NS_PER_S
            self.get_logger().error(f"control law failed at t = {t_s:.3f} s: {failure}")
            self.pub_events.publish(String(data=topics.study_event_json(
                "controller_failure", t_s, reason=failure)))

    def _warn_off_period(self, gap_ns: int) -> None:
        period_ns = self.core.period_ns
        report = self.reasons.record(OFF_PERIOD, (
            f"joint states {gap_ns / 1e6:.3f} ms apart, not one period of "
            f"{period_ns / 1e6:.3f} ms (rate_hz = {NS_PER_S / period_ns:g}): the simulator "
            "runs at another rate_hz, or states are lost; the law assumes one period"))
        if report is not None:
            self._emit(report)

    def _emit(self, report: Report) -> None:
        self.get_logger().warning(report.line)

    def _flush_log(self) -> None:
        """Report the counts the throttle held back once their second has passed."""
        for report in self.reasons.due():
            self._emit(report)

    def _readers_matched(self) -> bool:
        """Every reader of each command (simulator, study collector, recorder) and of the
        internals (all but the simulator) is matched: one matched later misses what came
        before. Checked until it first holds."""
        want = self.min_command_subscribers
        self._readers_ready = (self.pub_cmd.get_subscription_count() >= want
                               and self.pub_internals.get_subscription_count() >= want - 1)
        if self._readers_ready:
            self.get_logger().info(f"{want} readers of {topics.EFFORT_COMMANDS.name} matched: "
                                   "answering joint states")
        return self._readers_ready


def main(args: Sequence[str] | None = None) -> None:
    """Console entry point `controller` (``ros2 run dualarm_controller controller``)."""
    run_node(ControllerNode, args)


if __name__ == "__main__":
    main()
