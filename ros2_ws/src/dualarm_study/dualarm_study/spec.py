"""A study's configuration, read and checked once: `load_spec` gives a StudySpec.

It holds the description and the nominal model built from it (once per study), the
scenario's timeline and the phase spans of its schedule, the controller file's gains
and the graph's one control rate (`rate_hz` under `/**` of the controller file), the
simulator's settings (its physics sub-step, command gate and safe action: the
simulator file's values over their schema, dualarm_sim.settings) and the divergence
limits. Everything a headless run and a graph run share is here, read once: the
runners take it as it is, and `node_parameters` gives each node of the graph the
parameter trees the spec was validated from and the simulator's settings (in the shape
of a ROS parameter file: `/**` for the rate, each node under its own name), so no node
reads a file and no node falls back on a default of its own for a value the spec holds.
"""

from __future__ import annotations

import copy
import dataclasses
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dualarm_controller.gains import (
    CONTROLLER_NODE,
    ControllerConfig,
    controller_config_from_parameters,
    controller_tree,
)
from dualarm_controller.laws import LAWS
from dualarm_description.model import (
    DESCRIPTION_TREE,
    Description,
    MultiArmModel,
    build_model,
    check_mass_matrix,
    description_from_parameters,
    description_tree,
)
from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    DEFAULT_DESCRIPTION_FILE,
    DEFAULT_SCENARIO_FILE,
    DEFAULT_SIMULATOR_FILE,
    RATE_PARAMETER,
    WILDCARD_NODE,
    ConfigError,
    control_rate_hz,
    node_parameters,
    resolve_path,
)
from dualarm_sim.faults import schedule_phases
from dualarm_sim.safe_action import check_hold_stability, smallest_joint_inertia_kgm2
from dualarm_sim.scenario import SCENARIO_TREE, Timeline, scenario_tree, timeline_from_parameters
from dualarm_sim.settings import SIMULATOR_NODE, SimulatorSettings, settings_from_parameters

from .analysis.metrics import PhaseSpan, phase_spans
from .closed_loop import DivergenceLimits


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
    #: The parameter trees the three were validated from, as the nodes get them: the
    #: description's (URDF paths made absolute), the timeline's, and the controller
    #: node's (without the rate, which goes to every node under `/**`).
    description_parameters: dict[str, Any]
    scenario_parameters: dict[str, Any] | None
    controller_parameters: dict[str, Any]
    #: The simulator file and its settings (substep_s, the command gate, the safe action):
    #: the headless runner's plant and the simulator node take them from here.
    simulator_file: Path
    simulator: SimulatorSettings
    #: Overrides of the controller file given for this study ("": the file's own).
    gain_set: str = ""
    direction_mode: str = ""
    #: When a run is declared lost, headless and over the graph (the collector) alike.
    limits: DivergenceLimits = DivergenceLimits()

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

    def with_timeline(self, timeline: Timeline,
                      parameters: dict[str, Any] | None = None) -> StudySpec:
        """The same study on another timeline (a sweep's case), built from ``parameters``
        (None: a headless run only; the graph's nodes would need them)."""
        return dataclasses.replace(self, scenario_file=Path(timeline.source), timeline=timeline,
                                   phases=spans_of(timeline, self.model, self.description),
                                   scenario_parameters=parameters)

    def with_simulator(self, **changes: Any) -> StudySpec:
        """The same study with some simulator settings changed (a benchmark's sub-step)."""
        return dataclasses.replace(self, simulator=dataclasses.replace(self.simulator,
                                                                       **changes))

    def node_parameters(self, law: str = "") -> dict[str, dict[str, Any]]:
        """What each node of the graph is given for this study (law "": the controller
        file's): node name -> its parameters (trees nested; the simulator its settings,
        every one), and `/**` -> the rate.

        Raises:
            ValueError: the timeline was given without its parameters (with_timeline).
        """
        if self.scenario_parameters is None:
            raise ValueError(f"{self.timeline.source}: a timeline without its parameters "
                             "runs headless only")
        trees = {DESCRIPTION_TREE: self.description_parameters,
                 SCENARIO_TREE: self.scenario_parameters}
        chosen = {"law": law, "gain_set": self.gain_set, "direction_mode": self.direction_mode}
        return {
            WILDCARD_NODE: {RATE_PARAMETER: self.rate_hz},
            SIMULATOR_NODE: {**trees, **self.simulator.parameters()},
            CONTROLLER_NODE: {**trees, **self.controller_parameters,
                              **{k: v for k, v in chosen.items() if v}},
            "scenario": {**trees, "use_sim_time": True},
        }


def spans_of(timeline: Timeline, model: MultiArmModel,
             description: Description) -> tuple[PhaseSpan, ...]:
    """The phases of a timeline's schedule (metrics.phase_spans, as for graph runs)."""
    schedule = schedule_phases(timeline, model.joint_names, description.arm_names)
    return tuple(phase_spans(schedule, model.joint_names, timeline.duration_s))


def load_spec(scenario: str | os.PathLike[str] | None = None,
              description: str | os.PathLike[str] | None = None,
              controller: str | os.PathLike[str] | None = None, *,
              simulator: str | os.PathLike[str] | None = None,
              gain_set: str | None = None, direction_mode: str | None = None) -> StudySpec:
    """Read and check a study's files (defaults: config/study_paper.yaml,
    config/dualarm.yaml, config/controller.yaml, config/simulator.yaml).

    Raises:
        ConfigError: naming the file and the field that is wrong (a hold the simulator's
            safe action could not keep stable at the rate: the simulator file).
    """
    description_file = resolve_path(description or DEFAULT_DESCRIPTION_FILE)
    scenario_file = resolve_path(scenario or DEFAULT_SCENARIO_FILE)
    controller_file = resolve_path(controller or DEFAULT_CONTROLLER_FILE)
    simulator_file = resolve_path(simulator or DEFAULT_SIMULATOR_FILE)
    desc_tree = description_tree(description_file)
    desc = description_from_parameters(desc_tree, str(description_file))
    model = build_model(desc)
    timeline_tree = scenario_tree(scenario_file)
    timeline = timeline_from_parameters(timeline_tree, str(scenario_file), model.joint_names,
                                        desc.arm_names)
    rate_hz = control_rate_hz(controller_file)  # refuses a rate named twice
    control_tree = {k: v for k, v in controller_tree(controller_file).items()
                    if k != RATE_PARAMETER}
    chosen = {"direction_mode": direction_mode} if direction_mode else {}
    config = controller_config_from_parameters({**control_tree, **chosen},
                                               str(controller_file), model.n_arms,
                                               model.n_joints, rate_hz, gain_set=gain_set)
    settings = settings_from_parameters(node_parameters(simulator_file, SIMULATOR_NODE),
                                        str(simulator_file))
    spec = StudySpec(description_file, scenario_file, controller_file, desc, model, timeline,
                     config, spans_of(timeline, model, desc), _absolute_urdfs(desc_tree, desc),
                     timeline_tree, control_tree, simulator_file, settings, gain_set or "",
                     direction_mode or "")
    plant = spec.plant_model()
    check_mass_matrix(plant)  # as build_model(plant=True) checks it
    # As the simulator node checks it at start-up, from the start pose q_d(0).
    try:
        check_hold_stability(settings.safe, rate_hz, smallest_joint_inertia_kgm2(
            plant, timeline.reference.evaluate(0.0)[0]))
    except ConfigError as exc:  # the gains are the simulator file's (or its schema's)
        raise ConfigError(simulator_file, "", exc.message) from None
    return spec


def _absolute_urdfs(tree: Any, desc: Description) -> dict[str, Any]:
    """The description tree with each arm's URDF as the path it was found at, so that a
    node started from any directory loads the same files."""
    out = copy.deepcopy(dict(tree))
    for arm in desc.arms:
        out[arm.name]["urdf"] = str(arm.urdf_path)
    return out


def check_laws(laws: list[str] | tuple[str, ...]) -> None:
    """ConfigError naming an unknown law and the known ones (the names are a user's)."""
    for name in laws:
        if name not in LAWS:
            raise ConfigError("", "", f"unknown controller '{name}' (known: {', '.join(LAWS)})")
