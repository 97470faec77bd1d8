"""`controller` node: a control law on /joint_states, answering with effort commands.

Publishes, for every joint state, the named command on /effort_commands (stamped
with the state it answers), the ros2_control arrays on
/<arm>_effort_controller/commands (joint order from the `joints.<arm>` parameter)
and the law's internals on /controller/internals. It sees only what a real
controller has: measured q and dq, its own commands and the nominal model.

Its rate is `rate_hz` (the `/**` key of the controller file, passed down to every node);
states whose stamps are not one period apart are answered, with a throttled warning.
The description, the reference and the gains come from ROS as parameter trees
(`description.*`, `scenario.*`, `gains.*`; `direction.*`, `reentry.*` and
`nussbaum_zeta_limit` only to change their schemas' defaults, dualarm_controller.gains),
loaded by rcl from parameter files (``--ros-args --params-file config/dualarm.yaml
--params-file config/controller.yaml --params-file config/study_paper.yaml``) and read
once at start-up; a later change of one is refused.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from dualarm_description.model import DESCRIPTION_TREE, build_model, description_from_parameters
from dualarm_description.reference import SCENARIO_TREE, reference_from_parameters
from dualarm_msgs_util import topics
from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    DEFAULT_DESCRIPTION_FILE,
    DEFAULT_SCENARIO_FILE,
    MAX_RATE_HZ,
    MIN_RATE_HZ,
    RATE_PARAMETER,
    given_by,
)
from dualarm_msgs_util.joint_io import all_finite, arrays_to_joint_state, joint_state_to_arrays
from dualarm_msgs_util.node_base import GuardedNode
from dualarm_msgs_util.node_main import NodeConfigError, run_node
from dualarm_msgs_util.parameters import (
    config_source,
    declare,
    declare_given,
    read_tree,
    refuse_tree_changes,
)
from dualarm_msgs_util.stamps import NS_PER_S, period_ns_of

from .controller import ControllerCore
from .gains import CONFIG_TREES, GAINS_TREE, controller_config_from_parameters
from .info import controller_info
from .laws import LAWS, make_law

#: Readers of a topic a graph of ours could have (the range of min_command_subscribers).
MAX_READERS = 1000
#: The reason key of the off-period warning (one line per second at most).
OFF_PERIOD = "off-period states"
#: The parameter trees read once at start-up.
_TREES = (DESCRIPTION_TREE, SCENARIO_TREE, *CONFIG_TREES)
#: The flat choices of the controller configuration ('' : its default).
_CHOICES = ("law", "gain_set", "direction_mode")


class ControllerNode(GuardedNode):
    """Parameters -> law and ControllerCore; one command per joint state."""

    def __init__(self, **kwargs) -> None:
        super().__init__("controller", **kwargs)
        p = {
            "law": declare(self, "law", "", f"control law ({', '.join(LAWS)}; '' : the "
                           "configuration's default)", read_only=True),
            "gain_set": declare(self, "gain_set", "", "gain set, one of gains.<set> ('' : "
                                "the configuration's default)", read_only=True),
            "direction_mode": declare(self, "direction_mode", "", "robust | paper ('' : the "
                                      "configuration's default)", read_only=True),
            "publish_ros2_control": declare(self, "publish_ros2_control", True,
                                            "also publish /<arm>_effort_controller/commands",
                                            read_only=True),
            "min_command_subscribers": declare(self, "min_command_subscribers", 0,
                                               "lockstep: answer states only once "
                                               "/effort_commands has this many readers (the "
                                               "simulator re-sends a state nobody answered)",
                                               read_only=True, low=0, high=MAX_READERS),
        }
        p["rate_hz"] = declare_given(self, RATE_PARAMETER, float,
                                     "control rate (Hz): the law's period, and the spacing "
                                     "the stamps of the joint states should have (the "
                                     "controller file's /** rate_hz)",
                                     missing=given_by(DEFAULT_CONTROLLER_FILE),
                                     read_only=True, low=MIN_RATE_HZ, high=MAX_RATE_HZ)
        if p["law"] and p["law"] not in LAWS:
            raise NodeConfigError(f"controller: parameter 'law' must be one of "
                                  f"{', '.join(LAWS)}, got {p['law']!r}")
        source = config_source(self)
        description = description_from_parameters(
            read_tree(self, DESCRIPTION_TREE, given_by(DEFAULT_DESCRIPTION_FILE)), source)
        arms = build_model(description)
        required = {GAINS_TREE: given_by(DEFAULT_CONTROLLER_FILE)}  # the others: their schemas
        given = {root: read_tree(self, root, required.get(root)) for root in CONFIG_TREES}
        chosen = {k: v for k, v in given.items() if v is not None}
        chosen.update((k, p[k]) for k in _CHOICES if p[k])
        config = controller_config_from_parameters(chosen, source, arms.n_arms, arms.n_joints,
                                                   p["rate_hz"])
        #: What the law and the core were built from (the tests compare it with a
        #: headless run's: one StudySpec, the same values).
        self.config = config
        reference = reference_from_parameters(
            read_tree(self, SCENARIO_TREE, given_by(DEFAULT_SCENARIO_FILE)), source,
            arms.joint_names, description.arm_names)
        self.law = make_law(config.law, arms, config.gains, config.dt_s)
        self.core = ControllerCore(self.law, reference, period_ns_of(config.rate_hz),
                                   config.reentry)
        self.joint_names = arms.joint_names
        self.arm_joints = {
            arm: list(declare(self, f"joints.{arm}", names,
                              f"ros2_control joint order of {arm}'s commands", read_only=True))
            for arm, names in zip(description.arm_names, arms.arm_joint_names, strict=True)}
        self.check_parameters_with(self._check_parameters)
        #: States dropped unanswered because a newer one was already waiting.
        self.skipped_states = 0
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
        self.pub_info.publish(String(data=json.dumps(controller_info(config, arms))))
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        self._state_sub = self.subscribe(JointState, topics.JOINT_STATES, self._on_state)
        self.get_logger().info(f"law '{config.law}' (gains '{config.gain_set}') on "
                               f"{len(self.joint_names)} joints at {config.rate_hz:g} Hz")

    def _check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a change of a tree read at start-up (the rest are read-only anyway)."""
        return refuse_tree_changes(params, _TREES) or SetParametersResult(successful=True)

    def _on_state(self, msg: JointState) -> None:
        """Answer the newest state waiting (a backlog after a pause is not live: only its
        newest state is), unless the core drops it as out of sequence."""
        msg = self._newest(msg)
        if not self._readers_ready and not self._readers_matched():
            return  # an answer now could miss a reader; the simulator sends the state again
        q, dq, effort, stamp_ns = joint_state_to_arrays(msg, self.joint_names)
        out = self.core.on_state(q, dq, stamp_ns, effort if len(msg.effort) else None)
        if out is None:
            self.refuse(f"{topics.JOINT_STATES.name} out of sequence", (
                f"ignored joint state: stamp {stamp_ns / NS_PER_S:.6g} s is out of sequence "
                "(waiting for the next state to confirm the jump)"))
            return
        if out.off_period_ns is not None:
            self._warn_off_period(out.off_period_ns)
        if out.resynced is not None:
            self._warn_resync(out.resynced, stamp_ns)
        self.pub_cmd.publish(arrays_to_joint_state(JointState, self.joint_names, None, None,
                                                   out.torque_nm, stamp_ns))
        for arm, pub in self.pub_arms.items():
            pub.publish(Float64MultiArray(data=[float(out.torque_nm[self._index[j]])
                                                for j in self.arm_joints[arm]]))
        if out.repeated:
            return
        names, values = topics.pack_signal_array(out.signals, self.joint_names)
        if all_finite(values):
            self.pub_internals.publish(arrays_to_joint_state(JointState, names, values,
                                                             stamp_ns=stamp_ns))
        else:
            self.note("non-finite internals", "the law's internals are not finite: not "
                      f"published (t = {stamp_ns / NS_PER_S:.3f} s)")
        failure = self.core.new_failure()
        if failure is not None:
            t_s = stamp_ns / NS_PER_S
            self.get_logger().error(f"control law failed at t = {t_s:.3f} s: {failure}")
            self.pub_events.publish(String(data=topics.study_event_json(
                "controller_failure", t_s, reason=failure)))

    def _newest(self, msg: JointState) -> JointState:
        """The newest state already received (this one if none came after it); the
        others are dropped, counted as skipped."""
        sub = self._state_sub
        while True:
            with sub.handle:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
            if taken is None:
                return msg
            msg = taken[0]
            self.skipped_states += 1

    def _warn_resync(self, why: str, stamp_ns: int) -> None:
        text = {"gap": "joint states were missed",
                "commands not applied": "the drives report torques other than the law's "
                                        "commands (commands lost, late, or the safe action)",
                "new run": "the joint states' time went back (a new run)",
                "joined": "the run was under way when this controller started"}[why]
        blend = (f"; re-entering along a {self.core.blend.duration_s:.2f} s blend"
                 if why != "new run" else "; the law starts afresh")
        self.note(f"resync {why}", f"resynchronised the law at t = {stamp_ns / NS_PER_S:.3f} s:"
                  f" {text}{blend}")

    def _warn_off_period(self, gap_ns: int) -> None:
        period_ns = self.core.period_ns
        self.note(OFF_PERIOD, (
            f"joint states {gap_ns / 1e6:.3f} ms apart, not one period of "
            f"{period_ns / 1e6:.3f} ms (rate_hz = {NS_PER_S / period_ns:g}): the simulator "
            "runs at another rate_hz, or states are lost; the law assumes one period"))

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
