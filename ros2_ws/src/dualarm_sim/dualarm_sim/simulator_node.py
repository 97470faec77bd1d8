"""`simulator` node: the dual-arm plant on the graph.

Publishes /clock then /joint_states (q, dq as the description's sensors read them,
exact without a `sensors` block; effort = the torque applied over the period that
led to the state, after saturation: the command, or the safe torque while it is in
force) each control period, and the simulator's truth (true q, dq, acceleration and
direction gain) on /simulator/ground_truth for analysis. Takes named effort commands on
/effort_commands and ros2_control commands on /<arm>_effort_controller/commands,
and fault messages on /scenario/faults and the whole schedule on /scenario/schedule (the
same messages, each taken once by its index).

Modes: `lockstep` advances one period only when the command answering the current
state (same stamp) has arrived; `realtime` runs a drift-free wall-clock loop (each
state leaves at a fixed deadline in its period, dualarm_sim.pacing) and holds the
latest command, falling back to the safe action (`safe_action`: hold
by default, see dualarm_sim.safe_action) when no valid command came for
`command_timeout_s`. In realtime mode a named command must also answer a recent
state: a stamp older than `max_command_age_s` or after the current sim time is
refused (stamp 0 is the state at t = 0; the ros2_control commands carry no stamp).

Its configuration comes from ROS as parameter trees (`description.*`, and
`scenario.*` for the start pose q_d(0); zeros without it) and `rate_hz`, loaded by rcl
from parameter files (`--ros-args --params-file config/dualarm.yaml --params-file
config/controller.yaml [--params-file config/study_paper.yaml]`); the trees are read
once at start-up and a later change of one is refused. Its settings (substep_s, the
command gate, the safe action) have their defaults, ranges and descriptions in
dualarm_sim.settings; a study gives it every one (StudySpec.node_parameters).

Every repeated warning (rejected commands and bad fault messages by reason, realtime
overruns, entering and leaving the safe action) goes through ThrottledReasons: at
most one line per reason per second, each with its counts.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence

import numpy as np
from rcl_interfaces.msg import ParameterEvent, SetParametersResult
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from dualarm_description.model import (
    DESCRIPTION_TREE,
    Description,
    build_model,
    description_from_parameters,
)
from dualarm_description.reference import SCENARIO_TREE, reference_from_parameters
from dualarm_msgs_util import topics
from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    DEFAULT_DESCRIPTION_FILE,
    MAX_RATE_HZ,
    MIN_RATE_HZ,
    RATE_PARAMETER,
    ConfigError,
    given_by,
)
from dualarm_msgs_util.errors import RefusedInput
from dualarm_msgs_util.joint_io import all_finite, arrays_to_joint_state
from dualarm_msgs_util.node_base import GuardedNode
from dualarm_msgs_util.node_main import NodeConfigError, run_node
from dualarm_msgs_util.parameters import (
    config_source,
    declare,
    declare_given,
    read_tree,
    refuse_tree_changes,
)
from dualarm_msgs_util.stamps import NS_PER_S, checked_stamp_ns, period_ns_of

from .fault_intake import DROPPED_EVENT_PERIOD_S, FaultIntake
from .graph_watch import GRAPH_CHECK_PERIOD_S, GraphWatch
from .pacing import DeadlinePacer
from .plant import MultiArmPlant
from .safe_action import (
    SAFE_ACTIONS,
    SafeSettings,
    check_hold_stability,
    smallest_joint_inertia_kgm2,
)
from .settings import RUN_SETTINGS, SETTINGS, TUNABLE
from .simulator import CommandRejected, SimulatorCore

MODES = ("lockstep", "realtime")
#: A realtime tick this many periods late resynchronises instead of catching up.
MAX_CATCH_UP_PERIODS = 10
#: The lockstep watchdog looks this often (wall s) whether a state went unanswered.
LOCKSTEP_WATCH_S = 0.05
#: Joint limit hits after a joint's first go to /study/events at most this often (wall s).
LIMIT_EVENT_PERIOD_S = 1.0
#: Numeric parameters that may change while the node runs (the settings' tunable ones,
#: and two of the run's); every other one is read-only.
_TUNABLE = (*(name for name in TUNABLE if name != "safe_action"), "republish_period_s",
            "stop_after_s")
#: The parameter trees read once at start-up (the scenario's for the start pose only).
_TREES = (DESCRIPTION_TREE, SCENARIO_TREE)
#: Tunable too, but a string (one of SAFE_ACTIONS).
_SAFE_ACTION = "safe_action"


class SimulatorNode(GuardedNode):
    """Parameters -> SimulatorCore, topics wired; the plant itself lives in the core."""

    def __init__(self, **kwargs) -> None:
        super().__init__("simulator", **kwargs)
        self.params = p = self._declare_parameters()
        description = self._build_core(p)
        self._wire_topics(description)
        self._clock_msg = Clock()
        self._last_command_wall = None
        self._silent = False
        self._published_ns: int | None = None
        self._pacer = DeadlinePacer(p["rate_hz"])  # realtime: when each state leaves
        self._rt_steps = 0
        self.overruns = 0
        self._plant_faulted = False  # the last period was a plant fault (state kept)
        self._limits_reported: dict[tuple[str, str], float] = {}  # (joint, kind): wall s
        self._last_publish_wall = 0.0
        self.finished = False
        self._started_wall = time.monotonic()
        self.graph = GraphWatch(self, description.arm_names, p["max_command_writers"],
                                self._started_wall)
        # The simulator owns sim time: its own loops run on the steady wall clock.
        self.every(GRAPH_CHECK_PERIOD_S, lambda: self.graph.check(self.core.t_s),
                   "the graph check")
        self.every(DROPPED_EVENT_PERIOD_S, self.intake.report_drops, "the dropped-fault report")
        if self.lockstep:
            self.every(min(p["republish_period_s"], LOCKSTEP_WATCH_S), self._lockstep_watch,
                       "the lockstep watch")
        else:
            self.every(1.0 / p["rate_hz"], self._realtime_tick, "the realtime tick")
        self.get_logger().info(
            f"simulating {len(self.core.joint_names)} joints of {', '.join(description.arm_names)}"
            f" in {p['mode']} mode at {p['rate_hz']:g} Hz")

    def _declare_parameters(self) -> dict:
        """Every flat parameter, declared with its descriptor; their values by name. The
        simulator's settings (substep_s, the command gate, the safe action) and the run's
        (mode, lockstep waits, stop time, graph check) take their defaults, ranges and
        descriptions from their schemas in dualarm_sim.settings; rate_hz has none."""
        declared = {s.name: declare(self, s.name, s.default, s.metadata["description"],
                                    read_only=s.metadata["read_only"], low=s.metadata["low"],
                                    high=s.metadata["high"])
                    for s in (*SETTINGS, *RUN_SETTINGS)}
        declared["rate_hz"] = declare_given(
            self, RATE_PARAMETER, float, "control rate (Hz): the period of each step (the /** "
            "rate_hz of the controller file, the graph's one)",
            missing=given_by(DEFAULT_CONTROLLER_FILE), read_only=True, low=MIN_RATE_HZ,
            high=MAX_RATE_HZ)
        return declared

    def _build_core(self, p: dict) -> Description:
        """The description and scenario trees -> SimulatorCore, checked; the description."""
        if p["mode"] not in MODES:
            raise NodeConfigError(f"simulator: parameter 'mode' must be one of "
                                  f"{', '.join(MODES)}, got {p['mode']!r}")
        try:
            safe = self._safe_settings()
        except ConfigError as exc:
            raise NodeConfigError(f"simulator: parameter {exc}") from None
        source = config_source(self)
        description = description_from_parameters(
            read_tree(self, DESCRIPTION_TREE, given_by(DEFAULT_DESCRIPTION_FILE)), source)
        arms = build_model(description, plant=True)
        q0 = np.zeros(arms.nv)
        scenario = read_tree(self, SCENARIO_TREE)
        if scenario is not None:
            q0 = reference_from_parameters(scenario, source, arms.joint_names,
                                           description.arm_names).evaluate(0.0)[0]
        # The hold gains act once per period: refuse a rate they cannot hold the plant at.
        self._hold_inertia_kgm2 = smallest_joint_inertia_kgm2(arms, q0)
        try:
            check_hold_stability(safe, p["rate_hz"], self._hold_inertia_kgm2)
        except ConfigError as exc:
            raise NodeConfigError(f"simulator: {exc}") from None
        self.lockstep = p["mode"] == "lockstep"
        # The safe action holds with the nominal robot's gravity, as a real drive would.
        self.core = SimulatorCore(MultiArmPlant(arms, p["substep_s"]), period_ns_of(p["rate_hz"]),
                                  p["safe_damping_nm_s_rad"], q0, safe=safe,
                                  nominal=build_model(description),
                                  max_command_age_ns=self._max_age_ns())
        self.arm_joints = {
            arm: list(declare(self, f"joints.{arm}", names,
                              f"ros2_control joint order of {arm}'s commands", read_only=True))
            for arm, names in zip(description.arm_names, arms.arm_joint_names, strict=True)}
        return description

    def _wire_topics(self, description: Description) -> None:
        """Parameter callbacks, publishers and subscriptions."""
        self.check_parameters_with(self._check_parameters)
        self.apply_parameters_with(self._apply_parameters)

        self.pub_clock = self.create_publisher(Clock, topics.CLOCK.name, topics.CLOCK.qos)
        self.pub_state = self.create_publisher(JointState, topics.JOINT_STATES.name,
                                               topics.JOINT_STATES.qos)
        self.pub_truth = self.create_publisher(JointState, topics.GROUND_TRUTH.name,
                                               topics.GROUND_TRUTH.qos)
        # Latched: a tool that joins after a fast lockstep run still learns it ended.
        self.pub_events = self.create_publisher(String, topics.STUDY_EVENTS.name,
                                                topics.STUDY_EVENTS.qos)
        self.subscribe(JointState, topics.EFFORT_COMMANDS, self._on_command)
        if not self.lockstep:  # ros2_control commands carry no stamp to lock onto
            for arm in description.arm_names:
                self.subscribe(Float64MultiArray, topics.ros2_control_topic(arm),
                               lambda msg, a=arm: self._on_arm_command(a, msg))
        self.intake = FaultIntake(self.core, self.note, self.get_logger().info,
                                  lambda event: self.pub_events.publish(String(data=event)))
        self.subscribe(ParameterEvent, topics.FAULTS, self.intake.on_fault)
        self.subscribe(ParameterEvent, topics.SCHEDULE, self.intake.on_schedule)

    def _safe_settings(self) -> SafeSettings:
        """The safe action from the parameters; ConfigError names a bad one."""
        return SafeSettings(**{f.name: self.params[f.name]
                               for f in dataclasses.fields(SafeSettings)})

    def _max_age_ns(self) -> int | None:
        """Realtime checks stamps; lockstep needs the exact stamp anyway."""
        return None if self.lockstep else int(round(self.params["max_command_age_s"] * NS_PER_S))

    def _check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a change of a tree read at start-up, a non-finite tunable value, an
        unknown safe action, or a change that would leave a `hold` unstable at rate_hz
        (rclpy already checked type, range, read-only)."""
        refused = refuse_tree_changes(params, _TREES)
        if refused is not None:
            return refused
        for param in params:
            if param.name in _TUNABLE and not math.isfinite(param.value):
                return SetParametersResult(successful=False,
                                           reason=f"{param.name} must be finite, got "
                                                  f"{param.value}")
            if param.name == _SAFE_ACTION and param.value not in SAFE_ACTIONS:
                return SetParametersResult(successful=False,
                                           reason=f"safe_action must be one of "
                                                  f"{', '.join(SAFE_ACTIONS)}, got "
                                                  f"{param.value!r}")
        safe_names = {f.name for f in dataclasses.fields(SafeSettings)}
        if any(param.name in safe_names for param in params):
            # All the changes together: raising Kp and Kd at once may be stable.
            wanted = {name: self.params[name] for name in safe_names}
            wanted.update({param.name: param.value for param in params
                           if param.name in safe_names})
            try:
                check_hold_stability(SafeSettings(**wanted), self.params["rate_hz"],
                                     self._hold_inertia_kgm2)
            except ConfigError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, params: list[Parameter]) -> None:
        """A change that was accepted acts from the next control period."""
        for param in params:
            if param.name in _TUNABLE or param.name == _SAFE_ACTION:
                self.params[param.name] = param.value
        self.core.safe.settings = self._safe_settings()
        self.core.max_command_age_ns = self._max_age_ns()

    # -- inputs ------------------------------------------------------------------------------
    def _commands_blocked(self) -> bool:
        """Another graph is reported, or seen and still being named."""
        return self.graph.blocked

    def _on_command(self, msg: JointState) -> None:
        if self._commands_blocked():
            return
        try:
            stamp = checked_stamp_ns(msg.header.stamp)
            self.core.offer_command(msg.name, msg.effort, stamp)
        except RefusedInput as exc:
            if not isinstance(exc, CommandRejected):  # the stamp: the core never saw it
                self.core.rejected[exc.kind] += 1
            self.note(f"{topics.EFFORT_COMMANDS.name} {exc.kind}",
                       f"rejected effort command ({exc})")
            return
        self._last_command_wall = time.monotonic()
        if self.lockstep and stamp == self._published_ns and not self.finished:
            self._advance()

    def _on_arm_command(self, arm: str, msg) -> None:
        if self._commands_blocked():
            return
        try:
            self.core.offer_arm_command(self.arm_joints[arm], msg.data)
        except CommandRejected as exc:
            topic = topics.ros2_control_topic(arm).name
            self.note(f"{topic} {exc.kind}", f"rejected effort command ({topic}: {exc})")
            return
        self._last_command_wall = time.monotonic()

    # -- output ------------------------------------------------------------------------------
    def publish_state(self) -> None:
        core = self.core
        t_ns = core.t_ns
        clock = self._clock_msg.clock
        clock.sec, clock.nanosec = divmod(t_ns, NS_PER_S)
        self.pub_clock.publish(self._clock_msg)
        # What the sensors read (sensors.py); the truth goes to /simulator/ground_truth.
        self.pub_state.publish(arrays_to_joint_state(
            JointState, core.joint_names, core.measured_q_rad, core.measured_dq_rad_s,
            core.reported_effort_nm(), t_ns))
        self._published_ns = t_ns
        self._last_publish_wall = time.monotonic()

    def _publish_truth(self, result) -> None:
        if not all_finite(result.true_accel):
            return  # a plant fault (reported on /study/events): no truth to tell
        names, values = topics.pack_signal_array(
            {"true_accel": result.true_accel, "direction_gain": result.direction_gain,
             "q": result.q_rad, "dq": result.dq_rad_s}, self.core.joint_names)
        self.pub_truth.publish(arrays_to_joint_state(JointState, names, values,
                                                     stamp_ns=result.t_ns))

    def _done(self) -> bool:
        stop = self.params["stop_after_s"]
        if stop > 0 and self.core.t_s >= stop - 1e-12:
            if not self.finished:
                self.finished = True
                self.get_logger().info(f"reached stop_after_s = {stop:g} s")
                self.pub_events.publish(String(data=topics.study_event_json(
                    "stopped", self.core.t_s, reason=f"reached stop_after_s = {stop:g} s")))
            return True
        return False

    def _report_step(self, result) -> None:
        """A plant fault (the state is kept, the node serves on) and joint limit hits go to
        /study/events: a joint's first hit at once, later ones at most once per
        LIMIT_EVENT_PERIOD_S per joint and kind, each event with the plant's count so far."""
        if result.plant_fault is not None and not self._plant_faulted:
            self.get_logger().error(f"plant fault: {result.plant_fault}",
                                    throttle_duration_sec=1.0)
            self.pub_events.publish(String(data=topics.study_event_json(
                "plant_fault", self.core.t_s, reason=result.plant_fault)))
        self._plant_faulted = result.plant_fault is not None
        for joint, kind in result.limit_hits:
            now = time.monotonic()
            last = self._limits_reported.get((joint, kind))
            if last is not None and now - last < LIMIT_EVENT_PERIOD_S:
                continue
            self._limits_reported[(joint, kind)] = now
            count = int(self.core.plant.limit_hits[kind][self.core.joint_names.index(joint)])
            if last is None:
                self.get_logger().warning(f"{joint} reached its {kind} limit at t = "
                                          f"{self.core.t_s:.3f} s (hits are counted)")
            self.pub_events.publish(String(data=topics.study_event_json(
                "joint_limit", self.core.t_s, joint=joint, kind=kind, count=count)))

    def _advance(self) -> None:
        result = self.core.step()
        self._report_step(result)
        if not self._done():
            self.publish_state()  # first: the controller can work while we write the truth
        self._publish_truth(result)

    # -- timing modes ------------------------------------------------------------------------
    def _still_checking_graph(self, now: float) -> bool:
        """Before the first state: the graph_check_s look for another graph, and any wait
        for the name of a writer it found."""
        return now - self._started_wall < self.params["graph_check_s"] or self.graph.naming

    def _lockstep_watch(self) -> None:
        """Publish the first state once the graph is ready; re-send a state nobody answered."""
        if self.finished:
            return
        if self._published_ns is None:
            if self._still_checking_graph(time.monotonic()):
                return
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
        if not self._pacer.started and self._still_checking_graph(now):
            return
        fresh = (not self._commands_blocked() and self._last_command_wall is not None
                 and now - self._last_command_wall <= self.params["command_timeout_s"])
        if not fresh and self._last_command_wall is not None and not self._silent:
            self.note("safe action", f"no valid command for "
                       f"{self.params['command_timeout_s']:g} s: applying the safe torque "
                       f"({self.core.safe.settings.describe()})")
        if fresh and self._silent:
            self.note("commands back", "commands are back: leaving the safe torque",
                       severity="info")
        self._silent = not fresh and self._last_command_wall is not None
        # Drift-free: sim time follows the wall clock. A late tick (a busy machine) runs
        # the periods it owes, up to MAX_CATCH_UP_PERIODS; beyond that it resynchronises
        # and says how many periods were lost rather than running ever further behind.
        pacer = self._pacer
        if not pacer.started:
            pacer.start(now, self._rt_steps)
        owed = pacer.owed(now, self._rt_steps)
        if owed > MAX_CATCH_UP_PERIODS:
            self.overruns += owed - 1
            self.note("realtime overrun", f"realtime overrun: {owed - 1} periods late; "
                       "resynchronising to the wall clock (counts are periods lost)",
                       count=owed - 1)
            self._rt_steps = int(self.core.t_s * self.params["rate_hz"] + 1e-6)
            pacer.start(now, self._rt_steps)
            owed = 1
        for _ in range(max(owed, 0)):
            result = self.core.step(use_command=fresh)
            self._report_step(result)
            self._publish_truth(result)  # before the wait: the controller's CPU after it
            # The state leaves at its period's deadline, not when the step is done: the
            # period a subscriber sees carries neither the tick's nor the step's jitter.
            pacer.wait_until(pacer.deadline(self._rt_steps))
            self._rt_steps += 1
            if self._done():
                return
            self.publish_state()


def main(args: Sequence[str] | None = None) -> None:
    """Console entry point `simulator` (``ros2 run dualarm_sim simulator``)."""
    run_node(SimulatorNode, args)


if __name__ == "__main__":
    main()
