"""`scenario` node: the fault timeline, and the fault state in force as parameters.

The whole schedule goes out at start-up on /scenario/faults (latched), each
message with its onset time (faults.py: ParameterEvents named as the parameters
below), so the simulator applies every fault at exactly its step even in lockstep;
and all of it in one latched message on /scenario/schedule, so that a late joiner
gets a schedule of any length (/scenario/faults keeps the last 100 messages).
The fault state is also this node's parameters: those of the schedule's phase in force
at the node's current time (so ``ros2 param get /scenario direction.arm1_joint1`` shows
the fault in force, also after a clock was moved back), each described with its range:

    direction.<joint>                      control-direction gain (-1 reversed)
    friction.<joint>.viscous_nm_s_rad      F_v
    friction.<joint>.coulomb_nm            F_c
    friction.<joint>.epsilon_rad_s         tanh smoothing velocity
    wrench.<arm>.force_n                   [fx, fy, fz] at the tool, world frame (N)
    wrench.<arm>.torque_nm                 [tx, ty, tz] (N*m)
    mass_scale.<arm>                       plant mass/inertia factor

The timeline and the description come from ROS as parameter trees (`scenario.*`,
`description.*`: ``--ros-args --params-file config/dualarm.yaml --params-file
config/study_paper.yaml``), read once at start-up; a later change of one is refused.

A value set by hand (``ros2 param set``, any SetParameters client, `dualarm
fault`) is validated with the scenario file's own rules, refused with a reason if
bad (or if the current time is one no stamp holds), and otherwise sent to the simulator
as a partial fault message stamped with the current sim time, and logged through the
throttle: it acts from the next control period and holds until the next scheduled phase.
`use_sim_time` is read at start-up, as on every dualarm node (node_base.GuardedNode).
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from typing import Any

from rcl_interfaces.msg import ParameterEvent, SetParametersResult
from rclpy.clock import JumpThreshold, TimeJump
from rclpy.duration import Duration
from rclpy.parameter import Parameter

from dualarm_description.model import DESCRIPTION_TREE, build_model, description_from_parameters
from dualarm_msgs_util import topics
from dualarm_msgs_util.config import (
    DEFAULT_DESCRIPTION_FILE,
    DEFAULT_SCENARIO_FILE,
    ConfigError,
    given_by,
)
from dualarm_msgs_util.node_base import GuardedNode
from dualarm_msgs_util.node_main import run_node
from dualarm_msgs_util.parameters import (
    config_source,
    declare,
    read_tree,
    refuse_tree_changes,
)
from dualarm_msgs_util.stamps import NS_PER_S

from .fault_messages import encode, onset_stamp_ns, schedule_message, schedule_messages
from .faults import apply_parameters, state_parameters
from .scenario import (
    MAX_COULOMB_NM,
    MAX_MASS_SCALE,
    MAX_TOOL_FORCE_N,
    MAX_TOOL_TORQUE_NM,
    MAX_VISCOUS_NM_S_RAD,
    MIN_DIRECTION_GAIN,
    MIN_EPSILON_RAD_S,
    MIN_MASS_SCALE,
    SCENARIO_TREE,
    FaultState,
    schedule_events,
    timeline_from_parameters,
)

#: How often (sim s) the node checks whether a scheduled phase has begun.
ANNOUNCE_PERIOD_S = 0.01
#: Where a refused parameter value is said to come from.
PARAMETER_SOURCE = "/scenario parameters"
_WRENCH_FIELDS = ("force_n", "torque_nm")
#: The parameter trees read once at start-up.
_TREES = (DESCRIPTION_TREE, SCENARIO_TREE)


def fault_parameters(state: FaultState, joints: Sequence[str], arms: Sequence[str],
                     default_mass_scale: Sequence[float]) -> dict[str, Any]:
    """The parameter names and values that state ``state`` (NaN mass scale: the default)."""
    out = state_parameters(state, joints, arms)
    for arm, scale in zip(arms, default_mass_scale, strict=True):
        out.setdefault(f"mass_scale.{arm}", float(scale))
    return out


def changed_values(values: dict[str, Any], names: Sequence[str]) -> dict[str, Any]:
    """The values a partial fault message carries for parameters ``names``.

    A wrench goes whole (force and torque of that arm): a message's wrench entry replaces
    the arm's wrench, as in a scenario file.
    """
    out: dict[str, Any] = {}
    for name in names:
        kind, _, rest = name.partition(".")
        if kind == "wrench":
            arm = rest.rpartition(".")[0]
            out.update({f"wrench.{arm}.{k}": values[f"wrench.{arm}.{k}"]
                        for k in _WRENCH_FIELDS})
        else:
            out[name] = values[name]
    return out


_DESCRIPTIONS = {
    "direction": "control-direction gain Pi of {0} (-1: reversed; "
                 f"{MIN_DIRECTION_GAIN:g} <= |Pi| <= 1)",
    "viscous_nm_s_rad": "viscous friction F_v of {0} (N*m*s/rad)",
    "coulomb_nm": "Coulomb friction F_c of {0} (N*m)",
    "epsilon_rad_s": "tanh smoothing velocity of {0}'s Coulomb friction (rad/s)",
    "force_n": "force at {0}'s tool, world frame (N)",
    "torque_nm": "torque at {0}'s tool, world frame (N*m)",
    "mass_scale": "plant mass/inertia factor of {0} (unknown to the controller)",
}


#: The range of each fault parameter (low, high; None: unbounded), as the scenario file's
#: rules have it (scenario.apply_fault_fields), for describe_parameters. rclpy refuses a
#: double outside its range itself, before our check; it ignores the range of a double
#: array, where it bounds each component and our check the wrench's size.
_RANGES: dict[str, tuple[float | None, float | None]] = {
    "direction": (-1.0, 1.0),
    "viscous_nm_s_rad": (0.0, MAX_VISCOUS_NM_S_RAD),
    "coulomb_nm": (0.0, MAX_COULOMB_NM),
    "epsilon_rad_s": (MIN_EPSILON_RAD_S, None),
    "force_n": (-MAX_TOOL_FORCE_N, MAX_TOOL_FORCE_N),
    "torque_nm": (-MAX_TOOL_TORQUE_NM, MAX_TOOL_TORQUE_NM),
    "mass_scale": (MIN_MASS_SCALE, MAX_MASS_SCALE),
}


def _kind(name: str) -> str:
    """The key of a fault parameter in _DESCRIPTIONS and _RANGES."""
    parts = name.split(".")
    return parts[0] if parts[0] in ("direction", "mass_scale") else parts[-1]


def _description(name: str) -> str:
    return _DESCRIPTIONS[_kind(name)].format(name.split(".")[1])


class ScenarioNode(GuardedNode):
    """Publishes the schedule, keeps the fault parameters, forwards hand-set faults."""

    def __init__(self, **kwargs) -> None:
        super().__init__("scenario", **kwargs)
        source = config_source(self)
        description = description_from_parameters(
            read_tree(self, DESCRIPTION_TREE, given_by(DEFAULT_DESCRIPTION_FILE)), source)
        arms = build_model(description)
        self.timeline = timeline_from_parameters(
            read_tree(self, SCENARIO_TREE, given_by(DEFAULT_SCENARIO_FILE)), source,
            arms.joint_names, description.arm_names)
        self.joints = list(arms.joint_names)
        self.arms = list(description.arm_names)
        self._default_mass_scale = [a.plant_mass_scale for a in description.arms]
        self.events = schedule_events(self.timeline)
        self.messages = schedule_messages(self.timeline, self.joints, self.arms,
                                          self.get_fully_qualified_name())
        self._state = self.events[0][2]
        self._fault_values = self._parameters_of(self._state)
        for name, value in self._fault_values.items():
            low, high = _RANGES[_kind(name)]
            declare(self, name, value, _description(name), low=low, high=high)
        self._scheduling = False
        self.check_parameters_with(self._check_faults)
        self.apply_parameters_with(self._forward_faults)

        self.pub = self.create_publisher(ParameterEvent, topics.FAULTS.name, topics.FAULTS.qos)
        for msg in self.messages:
            self.pub.publish(msg)
        # All of it in one message too: /scenario/faults keeps the last 100 for late joiners.
        self.pub_schedule = self.create_publisher(ParameterEvent, topics.SCHEDULE.name,
                                                  topics.SCHEDULE.qos)
        self.pub_schedule.publish(schedule_message(self.messages,
                                                   self.get_fully_qualified_name()))
        self._onsets_s = [onset for onset, _, _ in self.events]
        #: The schedule event whose state the parameters show (the first at start-up).
        self._shown = 0
        self._announcer = self.every(ANNOUNCE_PERIOD_S, self._announce,
                                     "the phase announcement", clock=self.get_clock())
        # rcl's timer on a clock moved back waits for its old next call time (silent until
        # sim time passes the old time again): a jump back is announced here, and the
        # timer restarted from the new time.
        self._jump_back = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1),
                          on_clock_change=True),
            post_callback=self.guard("the clock jump", self._on_clock_jump))
        self.get_logger().info(f"published {len(self.messages)} fault phases from "
                               f"{self.timeline.source}")

    def _parameters_of(self, state: FaultState) -> dict[str, Any]:
        return fault_parameters(state, self.joints, self.arms, self._default_mass_scale)

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds / NS_PER_S

    def _in_force(self, t_s: float) -> int:
        """The schedule event in force at `t_s`: the last one begun by then."""
        return max(bisect.bisect_right(self._onsets_s, t_s) - 1, 0)

    def _on_clock_jump(self, _jump: TimeJump) -> None:
        self._announcer.reset()
        self._announce()

    def _announce(self) -> None:
        """Show the fault state of the schedule event in force at the current time as
        parameters. The time decides, not the order: a clock that jumps ahead shows the
        phase it lands in (not each one passed), one that is moved back (a second /clock
        writer) shows the phase of the new time again."""
        t = self._now_s()
        shown = self._in_force(t)
        if shown == self._shown:
            return
        back = shown < self._shown
        self._shown = shown
        onset, phase, state = self.events[shown]
        self._state = state
        self._scheduling = True
        try:
            self.set_parameters([Parameter(n, value=v)
                                 for n, v in self._parameters_of(state).items()])
        finally:
            self._scheduling = False
        what = f"phase '{phase}'" if phase else "the defaults (no phase)"
        if back:
            self.note("sim time went back", f"sim time went back to t = {t:.3f} s: {what} "
                      f"(from t = {onset:g} s) is in force again")
        else:
            self.note("phase announced", f"{what} from t = {onset:g} s", severity="info")

    def _check_faults(self, params: list[Parameter]) -> SetParametersResult:
        """Refuse a change of a tree read at start-up; validate fault parameters with the
        scenario file's rules, refusing a bad one with a reason."""
        refused = refuse_tree_changes(params, _TREES)
        if refused is not None:
            return refused
        changed = [p for p in params if p.name in self._fault_values]
        if not changed:
            return SetParametersResult(successful=True)
        values = {**self._fault_values, **{p.name: p.value for p in changed}}
        try:
            apply_parameters(changed_values(values, [p.name for p in changed]), self._state,
                             self.joints, self.arms, PARAMETER_SOURCE)
        except ConfigError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        if not self._scheduling:
            try:  # here, not where it is sent: a value taken must go out
                onset_stamp_ns(max(self._now_s(), 0.0))
            except ValueError as exc:
                return SetParametersResult(successful=False, reason=(
                    f"{PARAMETER_SOURCE}: {changed[0].name}: a fault set by hand acts from "
                    f"the current time, which no fault message can carry: {exc}"))
        return SetParametersResult(successful=True)

    def _forward_faults(self, params: list[Parameter]) -> None:
        """Send a hand-set change to the simulator, from the current sim time on."""
        names = [p.name for p in params if p.name in self._fault_values]
        self._fault_values.update({p.name: p.value for p in params if p.name in names})
        if self._scheduling or not names:
            return
        values = self._fault_values
        sent = changed_values(values, names)
        self._state = apply_parameters(sent, self._state, self.joints, self.arms,
                                       PARAMETER_SOURCE)
        onset = max(self._now_s(), 0.0)
        self.pub.publish(encode(onset, sent, complete=False,
                                source=self.get_fully_qualified_name()))
        # Through the throttle: a client setting faults in a loop must not flood the log.
        self.note("fault set by hand", f"fault set by hand at t = {onset:.3f} s: "
                  + ", ".join(f"{n} = {values[n]}" for n in names), severity="info")


def main(args: Sequence[str] | None = None) -> None:
    """Console entry point `scenario` (``ros2 run dualarm_sim scenario``)."""
    run_node(ScenarioNode, args)


if __name__ == "__main__":
    main()
