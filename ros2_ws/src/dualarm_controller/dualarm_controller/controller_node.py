"""`controller` node: a control law on /joint_states, answering with effort commands.

Publishes, for every joint state, the named command on /effort_commands (stamped
with the state it answers), the ros2_control arrays on
/<arm>_effort_controller/commands (joint order from the `joints.<arm>` parameter)
and the law's internals on /controller/internals. It sees only what a real
controller has: measured q and dq, its own commands and the nominal model.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util import topics
from dualarm_msgs_util.joint_io import (
    JointNameError,
    arrays_to_joint_state_bytes,
    joint_state_bytes_to_arrays,
)
from dualarm_sim.model import build_model, load_description
from dualarm_sim.scenario import load_timeline

from .controller import ControllerCore
from .gains import load_controller_config
from .laws import LAWS, make_law

NS = 1_000_000_000


class ControllerNode:
    def __init__(self, parameter_overrides: dict | None = None,
                 args: Sequence[str] | None = None) -> None:
        node = rt.create_node("controller", parameter_overrides=parameter_overrides, args=args)
        self.node = node
        p = {name: node.declare_parameter(name, default).value for name, default in (
            ("law", ""),
            ("gain_set", ""),
            ("direction_mode", ""),
            ("controller_file", "config/controller.yaml"),
            ("description_file", "config/dualarm.yaml"),
            ("scenario_file", "config/study_paper.yaml"),
            ("publish_ros2_control", True),
        )}
        if p["law"] and p["law"] not in LAWS:
            raise rt.ParameterError(f"controller: parameter 'law' must be one of "
                                    f"{', '.join(LAWS)}, got {p['law']!r}")
        description = load_description(p["description_file"])
        arms = build_model(description)
        config = load_controller_config(p["controller_file"], arms.n_arms, arms.n_joints,
                                        gain_set=p["gain_set"] or None, law=p["law"] or None,
                                        direction_mode=p["direction_mode"] or None)
        if config.law not in LAWS:
            raise rt.ParameterError(f"controller: law {config.law!r} from "
                                    f"{config.source} is not one of {', '.join(LAWS)}")
        timeline = load_timeline(p["scenario_file"], arms.joint_names, description.arm_names)
        self.law = make_law(config.law, arms, config.gains, config.dt_s)
        self.core = ControllerCore(self.law, timeline.reference)
        self.joint_names = arms.joint_names
        self.arm_joints = {
            arm: list(node.declare_parameter(f"joints.{arm}", names).value)
            for arm, names in zip(description.arm_names, arms.arm_joint_names, strict=True)}
        self.rejected = 0

        self._js = rt.message_type(topics.JOINT_STATES.ros_type)
        self._array = rt.message_type("std_msgs/msg/Float64MultiArray")
        self._string = rt.message_type("std_msgs/msg/String")
        self.pub_cmd = node.create_publisher(self._js, topics.EFFORT_COMMANDS.name,
                                             topics.EFFORT_COMMANDS.qos)
        self.pub_internals = node.create_publisher(self._js, topics.CONTROLLER_INTERNALS.name,
                                                   topics.CONTROLLER_INTERNALS.qos)
        self.pub_arms = {}
        if p["publish_ros2_control"]:
            for arm in description.arm_names:
                spec = topics.ros2_control_topic(arm)
                self.pub_arms[arm] = node.create_publisher(self._array, spec.name, spec.qos)
        self.pub_events = node.create_publisher(self._string, topics.STUDY_EVENTS.name,
                                                topics.STUDY_EVENTS.qos)
        info = node.create_publisher(self._string, topics.CONTROLLER_INFO.name,
                                     topics.CONTROLLER_INFO.qos)
        info.publish(self._string(data=json.dumps({
            "law": config.law, "gain_set": config.gain_set, "rate_hz": config.rate_hz,
            "joints": self.joint_names, "n_arms": arms.n_arms,
            "arms": description.arm_names,
            "signals": list(self.law.internal_names) + ["q_d"]})))
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        # raw: states are read and commands written as CDR bytes (the lockstep hot path)
        node.create_subscription(self._js, topics.JOINT_STATES.name, self._on_state,
                                 topics.JOINT_STATES.qos, raw=True)
        node.get_logger().info(f"law '{config.law}' (gains '{config.gain_set}') on "
                               f"{len(self.joint_names)} joints")

    def _on_state(self, data: bytes) -> None:
        try:
            q, dq, _, stamp_ns = joint_state_bytes_to_arrays(data, self.joint_names)
        except JointNameError as exc:
            self.rejected += 1
            self.node.get_logger().warning(f"ignored joint state: {exc}",
                                           throttle_duration_sec=1.0)
            return
        out = self.core.on_state(q, dq, stamp_ns)
        self.pub_cmd.publish(arrays_to_joint_state_bytes(self.joint_names, None, None,
                                                         out.torque_nm, stamp_ns))
        for arm, pub in self.pub_arms.items():
            pub.publish(self._array(data=[float(out.torque_nm[self._index[j]])
                                          for j in self.arm_joints[arm]]))
        if out.repeated:
            return
        names, values = topics.pack_signal_array(out.signals, self.joint_names)
        self.pub_internals.publish(arrays_to_joint_state_bytes(names, values, stamp_ns=stamp_ns))
        if self.core.failure and not self.core.failure_reported:
            self.core.failure_reported = True
            t_s = stamp_ns / NS
            self.node.get_logger().error(f"control law failed at t = {t_s:.3f} s: "
                                         f"{self.core.failure}")
            self.pub_events.publish(self._string(data=json.dumps({
                "event": "controller_failure", "t_s": t_s, "reason": self.core.failure})))


def build(parameter_overrides: dict | None = None,
          args: Sequence[str] | None = None) -> ControllerNode:
    return ControllerNode(parameter_overrides, args)


def main(args: Sequence[str] | None = None) -> None:
    from dualarm_msgs_util.node_main import run_node

    run_node(lambda: build(), args)


if __name__ == "__main__":
    main()
