"""A sweep's cases: typed records drawn up front from one seed, and each as the scenario
node's parameters (the timeline a run takes, or a file `dualarm study --scenario` reruns).

A case is frozen data (it pickles to worker processes and cluster workers, compares
equal when drawn again from the same seed, and prints in a report); its fields carry
their units, and cases.csv's columns and the scenario file are made from them.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualarm_msgs_util.config import WILDCARD_NODE, parameter_file_text
from dualarm_msgs_util.errors import ConfigError
from dualarm_sim.scenario import SCENARIO_TREE, Timeline, timeline_from_parameters

from .config import SweepConfig
from .robots import robot_of

#: The kind of a case without direction faults (its own fault-free reference run).
NO_DIRECTION_FAULT = "none"
#: Kinds whose second event restores every joint (no new direction gains).
_RESTORING_KINDS = ("restore", NO_DIRECTION_FAULT)
#: The kind whose second event adds its joints to the first event's.
_CUMULATIVE = "cumulative"


@dataclass(frozen=True)
class ToolForce:
    """A constant force on one arm's tool, in world axes, from `onset_s` to the end."""

    #: Which arm (0-based, in the description's arm order; cases.csv counts from 1).
    arm_index: int
    force_n: tuple[float, float, float]
    onset_s: float

    @property
    def magnitude_n(self) -> float:
        return float(np.linalg.norm(self.force_n))


@dataclass(frozen=True)
class SweepCase:
    """One drawn case: a plant (mass errors, tool force) and two direction events.

    From `first_fault_s` the joints of `first_direction_gains` have those actuator
    direction gains (joint name -> gain, the others +1); from `second_fault_s` those of
    `second_direction_gains` (empty: every actuator restored). The mappings are never
    mutated: a frozen case shares them with every copy.
    """

    #: K of `dualarm sweep --case K` (cases.csv's `case`).
    index: int
    #: One of config.KINDS: restore, swap, cumulative or none.
    kind: str
    #: Per arm, the plant's mass and inertia factor; None: the described plant.
    mass_scales: tuple[float, ...] | None
    tool_force: ToolForce | None
    first_fault_s: float
    second_fault_s: float
    first_direction_gains: Mapping[str, float]
    second_direction_gains: Mapping[str, float]

    @property
    def has_direction_faults(self) -> bool:
        return bool(self.first_direction_gains or self.second_direction_gains)

    @property
    def mass_error(self) -> float:
        """The largest |plant mass factor - 1| of the case's arms (0: no mass error)."""
        return (max((abs(m - 1.0) for m in self.mass_scales), default=0.0)
                if self.mass_scales else 0.0)

    @property
    def force_magnitude_n(self) -> float:
        """|tool force| (0: no tool force)."""
        return self.tool_force.magnitude_n if self.tool_force else 0.0

    def event_windows(self, duration_s: float) -> tuple[tuple[float, float], ...]:
        """(onset, end) of each direction event: the first ends where the second starts,
        the second at the end of the run."""
        return ((self.first_fault_s, self.second_fault_s), (self.second_fault_s, duration_s))


def make_case(rng: np.random.Generator, index: int, config: SweepConfig) -> SweepCase:
    """One random case. The order of the draws is part of the seed's meaning: changing
    it changes every sweep that was ever reported for a seed."""
    robot = robot_of(config)
    joints = robot.joint_names
    n_arms = len(robot.arm_names)
    mass = (tuple(float(rng.uniform(*config.mass_scale)) for _ in range(n_arms))
            if rng.random() < config.mass_probability else None)
    tool_force = None
    if rng.random() < config.force_probability:
        v = rng.normal(size=3)
        v = v / np.linalg.norm(v) * rng.uniform(*config.force_magnitude_n)
        x, y, z = v.tolist()
        tool_force = ToolForce(arm_index=int(rng.integers(n_arms)), force_n=(x, y, z),
                               onset_s=float(rng.uniform(*config.force_onset_s)))
    first_s = float(rng.uniform(*config.first_fault_s))
    second_s = first_s + float(rng.uniform(*config.second_fault_after_s))

    def pick() -> dict[str, float]:
        k = min(int(rng.choice(config.joint_count_choices)), len(joints))
        chosen = rng.choice(len(joints), size=k, replace=False)
        return {joints[j]: float(rng.choice(config.fault_gain_choices)) for j in chosen}

    kind = str(rng.choice(config.kind_choices))
    first = {} if kind == NO_DIRECTION_FAULT else pick()
    second = {} if kind in _RESTORING_KINDS else pick()
    if kind == _CUMULATIVE:
        second = first | second
    return SweepCase(index=index, kind=kind, mass_scales=mass, tool_force=tool_force,
                     first_fault_s=first_s, second_fault_s=second_s,
                     first_direction_gains=first, second_direction_gains=second)


def draw_cases(n: int, seed: int, config: SweepConfig) -> list[SweepCase]:
    if n < 1:
        raise ValueError(f"--cases must be at least 1, got {n}")
    rng = np.random.default_rng(seed)
    return [make_case(rng, i, config) for i in range(n)]


def case_parameters(case: SweepCase, config: SweepConfig, with_direction: bool = True) -> dict:
    """The case as the scenario node's parameters (what `--case K` writes to a file)."""
    arm_names = robot_of(config).arm_names
    force = case.tool_force
    events = {0.0: "start", case.first_fault_s: "fault1", case.second_fault_s: "fault2"}
    if force:
        events[force.onset_s] = events.get(force.onset_s, "force")
    times = sorted(events) + [config.duration_s]
    phases: dict[str, dict] = {}
    for k in range(len(times) - 1):
        t = times[k]
        ph: dict = {"t_start_s": t, "t_end_s": times[k + 1]}
        if case.mass_scales:
            ph["mass_scale"] = dict(zip(arm_names, case.mass_scales, strict=True))
        if force and t >= force.onset_s:
            ph["wrench"] = {arm_names[force.arm_index]: {"force_n": list(force.force_n)}}
        if with_direction:
            if t >= case.second_fault_s:
                ph["direction"] = dict(case.second_direction_gains)
            elif t >= case.first_fault_s:
                ph["direction"] = dict(case.first_direction_gains)
        phases[f"p{k}_{events[t]}"] = ph
    return {"duration_s": config.duration_s, "reference": config.reference,
            "defaults": {"friction": {"default": config.friction}}, "phases": phases}


def case_timeline(case: SweepCase, config: SweepConfig,
                  with_direction: bool = True) -> Timeline:
    robot = robot_of(config)
    return timeline_from_parameters(case_parameters(case, config, with_direction),
                                    f"<case {case.index}>", robot.joint_names,
                                    robot.arm_names)


def write_case_scenario(case: SweepCase, config: SweepConfig, path: str | os.PathLike[str],
                        seed: int | None = None) -> Path:
    """Case K as a scenario file `dualarm study --scenario FILE` reruns."""
    out = Path(path)
    seeded = f" (seed {seed})" if seed is not None else ""
    header = [f"# dualarm sweep case {case.index}{seeded}, kind {case.kind}",
              f"# drawn with {config.source}; rerun: dualarm study --scenario {out}",
              f"# first fault at {case.first_fault_s:.3f} s: "
              f"{dict(case.first_direction_gains) or 'none'}",
              f"# second fault at {case.second_fault_s:.3f} s: "
              f"{dict(case.second_direction_gains) or 'none'}"]
    # Under `/**`, as config/study_paper.yaml: nodes started with the file get the timeline.
    body = parameter_file_text({WILDCARD_NODE: {SCENARIO_TREE: case_parameters(case, config)}},
                               out)
    try:
        if out.parent != Path(""):
            out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("\n".join(header) + "\n" + body)
    except OSError as exc:
        raise ConfigError(out, "", f"cannot write the scenario file ({exc.strerror or exc})"
                          ) from None
    return out
