"""The study's timeline: reference trajectory and fault phases, read from parameters.

A phase states the complete fault state while it lasts (friction, wrenches,
control-direction gains, mass scaling); only `defaults` carry across phases.
Outside every phase the defaults hold. Joints and arms are named, never indexed.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dualarm_description.reference import SCENARIO_TREE, Reference, reference_from_fields
from dualarm_msgs_util.config import (
    ConfigError,
    Fields,
    node_parameters,
    resolve_path,
)
from dualarm_msgs_util.stamps import MAX_STAMP_S

#: The node whose own parameters older scenario files hold the timeline in.
SCENARIO_NODE = "scenario"
FRICTION_DEFAULT_KEY = "default"
#: The most phases a scenario may have. Its schedule has at most 2 * MAX_PHASES + 1
#: messages (the defaults before the first phase, each phase, the defaults after each one
#: no phase follows at once): at most faults.MAX_SCHEDULE_MESSAGES, which all travel in
#: one latched message on /scenario/schedule (about 3 MB at this bound). 10,000 phases
#: were taken, and the graph then waited for a schedule it never completed.
MAX_PHASES = 499
#: A tool force beyond this (N) is no disturbance a 100 N*m arm could meet: refused.
MAX_TOOL_FORCE_N = 1000.0
#: The same for a tool torque (N*m): it reaches each revolute joint about its unit axis
#: one to one (the angular Jacobian's columns are the axes), so this is ten times what a
#: 100 N*m drive can hold; unbounded, 1e160 N*m overflowed the plant to inf.
MAX_TOOL_TORQUE_NM = 1000.0
#: Friction the plant integrates (implicitly) and still honours. Far beyond any joint (a
#: 1e12 N*m*s/rad joint is welded); larger values would only risk overflow.
MAX_VISCOUS_NM_S_RAD = 1e12
MAX_COULOMB_NM = 1e12
#: Smoothing velocity floor: 1e-12 rad/s is already an ideal Coulomb law at double
#: precision; below it F_c / eps (the friction slope) could overflow.
MIN_EPSILON_RAD_S = 1e-12
#: A direction gain smaller than this in size is refused, as 0 is: the joint is then
#: practically uncontrollable (its drive would need 100 times the torque commanded; a
#: gain of -1e-300 passed as a valid "fault").
MIN_DIRECTION_GAIN = 0.01
#: A plant mass factor outside this range is no modelling error but another robot.
MIN_MASS_SCALE = 1e-3
MAX_MASS_SCALE = 1e3


@dataclass(frozen=True)
class FaultState:
    """What the plant suffers at one instant. Arrays are stacked arm1-then-arm2."""

    direction_gain: np.ndarray            # Pi, per joint (-1 reversed; 0.01 <= |Pi| <= 1)
    viscous_nm_s_rad: np.ndarray          # F_v per joint
    coulomb_nm: np.ndarray                # F_c per joint
    epsilon_rad_s: np.ndarray             # tanh smoothing velocity per joint
    wrench_world: np.ndarray              # (K, 6): force N, torque N*m at each tool frame
    mass_scale: np.ndarray                # (K,) plant mass/inertia factor per arm


@dataclass(frozen=True)
class Phase:
    name: str
    t_start_s: float
    t_end_s: float
    faults: FaultState


@dataclass(frozen=True)
class Timeline:
    """Phases in time order with the defaults that hold outside them."""

    phases: tuple[Phase, ...]
    defaults: FaultState
    duration_s: float
    reference: Reference
    source: str = "<scenario>"
    _starts: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_starts", np.array([p.t_start_s for p in self.phases]))

    def phase_index(self, t_s: float) -> int | None:
        """Index of the phase containing t (phases are [t_start, t_end)), else None."""
        i = int(np.searchsorted(self._starts, t_s, side="right")) - 1
        if i >= 0 and t_s < self.phases[i].t_end_s:
            return i
        return None

    def faults_at(self, t_s: float) -> FaultState:
        i = self.phase_index(t_s)
        return self.defaults if i is None else self.phases[i].faults


def load_timeline(
    path: str | os.PathLike[str], joint_names: list[str], arm_names: list[str]
) -> Timeline:
    """Read the `scenario.*` tree of a ROS 2 parameter file."""
    path = resolve_path(path)
    return timeline_from_parameters(scenario_tree(path), str(path), joint_names, arm_names)


def scenario_tree(path: Path) -> dict[str, Any]:
    """The `scenario.*` tree of a parameter file: under `/**` (every node that needs the
    timeline gets it from ROS), or, in older files, the `scenario` node's parameters."""
    params = node_parameters(path, SCENARIO_NODE)
    tree = params.get(SCENARIO_TREE)
    return tree if isinstance(tree, dict) else params


def timeline_from_parameters(
    params: dict[str, Any], source: str, joint_names: list[str], arm_names: list[str]
) -> Timeline:
    """Validate and build a timeline; errors name the file, the phase and the field."""
    root = Fields(params, source)
    n_arms = len(arm_names)
    if n_arms == 0 or len(joint_names) % n_arms:
        raise ConfigError(source, "", "joint names do not split evenly over the arms")
    n = len(joint_names) // n_arms
    # Every onset of the schedule goes out as a ROS stamp (int32 seconds): a scenario
    # longer than a stamp holds left the scenario node a ValueError at start-up.
    duration = root.number("duration_s", strictly_positive=True, high=MAX_STAMP_S)
    reference = reference_from_fields(root.sub("reference", required=True), n, n_arms)
    base = healthy_faults(len(joint_names), n_arms)
    defaults = apply_fault_fields(root.sub("defaults"), base, joint_names, arm_names)

    phases_f = root.sub("phases")
    if len(phases_f.keys()) > MAX_PHASES:
        raise root.error("phases", f"{len(phases_f.keys())} phases; a scenario has at most "
                                   f"{MAX_PHASES} (its schedule must reach every node)")
    phases = []
    for name in phases_f.keys():
        pf = phases_f.sub(name)
        t0 = pf.number("t_start_s", low=0.0)
        t1 = pf.number("t_end_s")
        if t1 <= t0:
            raise pf.error("t_end_s", f"must be after t_start_s ({t0:g} s), got {t1:g}")
        if t0 >= duration:
            raise pf.error("t_start_s", f"starts at or after duration_s ({duration:g} s)")
        allowed = {"t_start_s", "t_end_s", "friction", "wrench", "direction", "mass_scale"}
        for key in pf.keys():
            if key not in allowed:
                raise pf.error(key, f"unknown field (expected one of {', '.join(sorted(allowed))})")
        phases.append(Phase(name, t0, min(t1, duration),
                            apply_fault_fields(pf, defaults, joint_names, arm_names)))
    phases.sort(key=lambda p: p.t_start_s)
    for prev, cur in zip(phases, phases[1:], strict=False):
        if cur.t_start_s < prev.t_end_s:
            raise ConfigError(source, f"phases.{cur.name}.t_start_s",
                              f"overlaps phase '{prev.name}' (ends at {prev.t_end_s:g} s)")
    return Timeline(tuple(phases), defaults, duration, reference, source)


def healthy_faults(nv: int, n_arms: int) -> FaultState:
    """No fault at all: healthy actuators, no friction, no wrench, description masses."""
    return FaultState(
        direction_gain=np.ones(nv),
        viscous_nm_s_rad=np.zeros(nv),
        coulomb_nm=np.zeros(nv),
        epsilon_rad_s=np.full(nv, 0.01),
        wrench_world=np.zeros((n_arms, 6)),
        mass_scale=np.full(n_arms, np.nan),
    )


def apply_fault_fields(f: Fields, base: FaultState, joints: list[str],
                       arms: list[str]) -> FaultState:
    """Apply the fault fields of one mapping (a phase, `defaults`, a message) over `base`."""
    gain = base.direction_gain.copy()
    fv, fc, eps = base.viscous_nm_s_rad.copy(), base.coulomb_nm.copy(), base.epsilon_rad_s.copy()
    wrench = base.wrench_world.copy()
    scale = base.mass_scale.copy()

    d = f.sub("direction")
    for joint in d.keys():
        value = d.number(joint, low=-1.0, high=1.0)
        if value == 0.0:
            raise d.error(joint, "a zero direction gain leaves the joint uncontrollable")
        if abs(value) < MIN_DIRECTION_GAIN:
            raise d.error(joint, f"|gain| = {abs(value):g} is below {MIN_DIRECTION_GAIN:g}: "
                                 "the joint is practically uncontrollable")
        gain[_joint_index(d, joint, joints)] = value

    fr = f.sub("friction")
    for key in fr.keys():
        entry = fr.sub(key)
        idx = slice(None) if key == FRICTION_DEFAULT_KEY else _joint_index(fr, key, joints)
        for k in entry.keys():
            if k not in ("viscous_nm_s_rad", "coulomb_nm", "epsilon_rad_s"):
                raise entry.error(k, "unknown friction field")
        if entry.has("viscous_nm_s_rad"):
            fv[idx] = entry.number("viscous_nm_s_rad", low=0.0, high=MAX_VISCOUS_NM_S_RAD)
        if entry.has("coulomb_nm"):
            fc[idx] = entry.number("coulomb_nm", low=0.0, high=MAX_COULOMB_NM)
        if entry.has("epsilon_rad_s"):
            eps[idx] = entry.number("epsilon_rad_s", strictly_positive=True,
                                    low=MIN_EPSILON_RAD_S)

    w = f.sub("wrench")
    for arm in w.keys():
        if arm not in arms:
            raise w.error(arm, f"unknown arm (arms: {', '.join(arms)})")
        entry = w.sub(arm)
        for k in entry.keys():
            if k not in ("force_n", "torque_nm"):
                raise entry.error(k, "unknown wrench field (force_n, torque_nm)")
        i = arms.index(arm)
        force = entry.numbers("force_n", [0.0, 0.0, 0.0], length=3)
        # hypot: the size of 1e160 N is 1e160, where a sum of squares overflows to inf.
        if math.hypot(*force) > MAX_TOOL_FORCE_N:
            raise entry.error("force_n", f"|force| = {math.hypot(*force):g} N is beyond "
                                         f"{MAX_TOOL_FORCE_N:g} N")
        torque = entry.numbers("torque_nm", [0.0, 0.0, 0.0], length=3)
        if math.hypot(*torque) > MAX_TOOL_TORQUE_NM:
            raise entry.error("torque_nm", f"|torque| = {math.hypot(*torque):g} N*m is "
                                           f"beyond {MAX_TOOL_TORQUE_NM:g} N*m")
        wrench[i, :3] = force
        wrench[i, 3:] = torque

    m = f.sub("mass_scale")
    for arm in m.keys():
        if arm not in arms:
            raise m.error(arm, f"unknown arm (arms: {', '.join(arms)})")
        scale[arms.index(arm)] = m.number(arm, strictly_positive=True, low=MIN_MASS_SCALE,
                                          high=MAX_MASS_SCALE)

    return FaultState(gain, fv, fc, eps, wrench, scale)


def _joint_index(f: Fields, joint: str, joints: list[str]) -> int:
    if joint not in joints:
        raise f.error(joint, f"unknown joint (joints: {', '.join(joints)})")
    return joints.index(joint)


def schedule_events(timeline: Timeline) -> list[tuple[float, str, FaultState]]:
    """(onset s, phase name, fault state) of the schedule: the defaults at t = 0 (unless a
    phase starts there), then each phase, and the defaults again where a phase ends and
    none follows at once. The defaults are no phase: their name is ""."""
    events: list[tuple[float, str, FaultState]] = [(0.0, "", timeline.defaults)]
    for p in timeline.phases:
        events.append((p.t_start_s, p.name, p.faults))
        nxt = timeline.phase_index(p.t_end_s)
        if p.t_end_s < timeline.duration_s and nxt is None:
            events.append((p.t_end_s, "", timeline.defaults))
    if len(events) > 1 and events[1][0] == 0.0:
        events.pop(0)
    return events
