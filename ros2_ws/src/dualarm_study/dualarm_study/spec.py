"""A study's configuration, read and checked once: `load_spec` gives a StudySpec.

It holds the description and the nominal model built from it (once per study), the
scenario's timeline and the phase spans of its schedule, the controller file's gains
and the graph's one control rate (`rate_hz` under `/**` of the controller file). The
runners take it as it is, and `node_parameters` hands each node of the graph the same
configuration, so no part of a study reads the files again on its own.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dualarm_controller.gains import ControllerConfig, load_controller_config
from dualarm_controller.laws import LAWS
from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    DEFAULT_DESCRIPTION_FILE,
    DEFAULT_SCENARIO_FILE,
    control_rate_hz,
    resolve_path,
)
from dualarm_sim.faults import schedule_phases
from dualarm_sim.model import (
    Description,
    MultiArmModel,
    build_model,
    check_mass_matrix,
    load_description,
)
from dualarm_sim.scenario import Timeline, load_timeline

from .analysis.metrics import PhaseSpan, phase_spans


@dataclass(frozen=True)
class StudySpec:
    """Everything a study runs from; build it with `load_spec`."""

    description_file: Path
    scenario_file: Path
    controller_file: Path
    description: Description
    #: The nominal model (the controller's); plants get copies (plant_model).
    model: MultiArmModel
    timeline: Timeline
    #: The controller file's configuration (its law; the gain set and direction mode
    #: below applied) at the graph's rate.
    controller: ControllerConfig
    phases: tuple[PhaseSpan, ...]
    #: Overrides of the controller file given for this study ("": the file's own).
    gain_set: str = ""
    direction_mode: str = ""

    @property
    def rate_hz(self) -> float:
        """The graph's control rate (Hz), for the simulator and the controller alike."""
        return self.controller.rate_hz

    @property
    def duration_s(self) -> float:
        return self.timeline.duration_s

    def law_config(self, law: str) -> ControllerConfig:
        """The controller configuration with `law` as its law."""
        check_laws([law])
        return dataclasses.replace(self.controller, law=law)

    def plant_model(self) -> MultiArmModel:
        """A model of its own for one plant (its mass faults rescale the inertias): the
        nominal one copied, with the description's plant mass scales, no URDF read."""
        arms = dataclasses.replace(self.model, model=copy.deepcopy(self.model.model))
        arms.set_mass_scales([a.plant_mass_scale for a in self.description.arms])
        return arms

    def with_timeline(self, timeline: Timeline) -> StudySpec:
        """The same study on another timeline (a sweep's case)."""
        return dataclasses.replace(self, scenario_file=Path(timeline.source), timeline=timeline,
                                   phases=spans_of(timeline, self.model, self.description))

    def node_parameters(self, law: str = "") -> dict[str, dict[str, Any]]:
        """Each node's parameters for this study (law "": the controller file's)."""
        files = {"description_file": str(self.description_file),
                 "scenario_file": str(self.scenario_file)}
        return {
            "simulator": {**files, "rate_hz": self.rate_hz},
            "controller": {**files, "controller_file": str(self.controller_file),
                           "rate_hz": self.rate_hz, "law": law, "gain_set": self.gain_set,
                           "direction_mode": self.direction_mode},
            "scenario": {**files, "use_sim_time": True},
        }


def spans_of(timeline: Timeline, model: MultiArmModel,
             description: Description) -> tuple[PhaseSpan, ...]:
    """The phases of a timeline's schedule (metrics.phase_spans, as for graph runs)."""
    schedule = schedule_phases(timeline, model.joint_names, description.arm_names)
    return tuple(phase_spans(schedule, model.joint_names, timeline.duration_s))


def load_spec(scenario: str | os.PathLike[str] | None = None,
              description: str | os.PathLike[str] | None = None,
              controller: str | os.PathLike[str] | None = None, *,
              gain_set: str | None = None, direction_mode: str | None = None) -> StudySpec:
    """Read and check a study's files (defaults: config/study_paper.yaml,
    config/dualarm.yaml, config/controller.yaml).

    Raises:
        ConfigError: naming the file and the field that is wrong.
    """
    description_file = resolve_path(description or DEFAULT_DESCRIPTION_FILE)
    scenario_file = resolve_path(scenario or DEFAULT_SCENARIO_FILE)
    controller_file = resolve_path(controller or DEFAULT_CONTROLLER_FILE)
    desc = load_description(description_file)
    model = build_model(desc)
    timeline = load_timeline(scenario_file, model.joint_names, desc.arm_names)
    rate_hz = control_rate_hz(controller_file)  # refuses a rate named twice
    config = load_controller_config(controller_file, model.n_arms, model.n_joints,
                                    gain_set=gain_set, direction_mode=direction_mode)
    spec = StudySpec(description_file, scenario_file, controller_file, desc, model, timeline,
                     dataclasses.replace(config, rate_hz=rate_hz),
                     spans_of(timeline, model, desc), gain_set or "", direction_mode or "")
    check_mass_matrix(spec.plant_model())  # as build_model(plant=True) checks it
    return spec


def check_laws(laws: list[str] | tuple[str, ...]) -> None:
    """ValueError naming an unknown law and the known ones."""
    for name in laws:
        if name not in LAWS:
            raise ValueError(f"unknown controller '{name}' (known: {', '.join(LAWS)})")
