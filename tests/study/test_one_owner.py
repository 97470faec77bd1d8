"""One owner per value (#19 item 3): every value a run uses is read from where it is
owned, and a missing required one is an error naming the file and the field."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
import yaml

from dualarm_controller.controller_node import ControllerNode
from dualarm_controller.direction.config import DirectionConfig
from dualarm_controller.gains import load_controller_config
from dualarm_controller.nussbaum import ZETA_LIMIT
from dualarm_controller.reentry import ReentryConfig
from dualarm_msgs_util.config import (
    RATE_PARAMETER,
    WILDCARD_NODE,
    ConfigError,
    write_parameter_file,
)
from dualarm_msgs_util.domains import release_domain_id
from dualarm_msgs_util.stamps import period_ns_of
from dualarm_sim.scenario_node import ScenarioNode
from dualarm_sim.settings import SETTINGS, SimulatorSettings
from dualarm_sim.simulator_node import SimulatorNode
from dualarm_study.closed_loop import DivergenceLimits
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.graph_collector import StudyCollector
from dualarm_study.node_processes import params_file_args
from dualarm_study.runner import law_metrics
from dualarm_study.spec import StudySpec, load_spec

from ..conftest import CONFIG, claim_domain_id


def _write(data: dict, path: Path) -> Path:
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_a_controller_file_without_the_rate_is_refused_naming_it(tmp_path):
    """The rate fell back to a silent 100.0 in gains.py when the file had none."""
    data = yaml.safe_load((CONFIG / "controller.yaml").read_text())
    del data[WILDCARD_NODE]
    path = _write(data, tmp_path / "controller.yaml")
    with pytest.raises(ConfigError) as info:
        load_controller_config(path, 2, 3)
    assert info.value.source == str(path)
    assert info.value.field == f"{WILDCARD_NODE}.{RATE_PARAMETER}"


# -- a study's values are required where they are owned ----------------------------------

#: The shipped files a study is made of, by what load_spec calls them.
STUDY_FILES = {"description": CONFIG / "dualarm.yaml", "scenario": CONFIG / "study_paper.yaml",
               "controller": CONFIG / "controller.yaml"}
#: Where each file's values sit (node, then tree), and how errors name them: the tree's
#: name is part of the field for the description only.
SECTIONS = {"description": ((WILDCARD_NODE, "description"), "description."),
            "scenario": ((WILDCARD_NODE, "scenario"), ""),
            "controller": (("controller",), ""), "rate": ((WILDCARD_NODE,), f"{WILDCARD_NODE}."),
            "simulator": (("simulator",), "")}
#: With the simulator file, whose values all have their default in its schema.
ALL_FILES = {**STUDY_FILES, "simulator": CONFIG / "simulator.yaml"}
#: Scenario fields whose absence means "no such fault" (healthy actuators, no friction, no
#: wrench, the description's masses), not a value taken from elsewhere.
FAULT_FIELDS = ("defaults", "direction", "friction", "wrench", "mass_scale")


def leaves(tree: Any, path: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    """The paths of a nested mapping's values (a list is one value)."""
    if not isinstance(tree, dict):
        return [path]
    return [leaf for key, value in tree.items() for leaf in leaves(value, (*path, key))]


def section(data: dict, kind: str) -> dict:
    node, *trees = SECTIONS[kind][0]
    out = data[node]["ros__parameters"]
    for tree in trees:
        out = out[tree]
    return out


def study_leaves() -> list[tuple[str, tuple[str, ...]]]:
    """(file kind, path in its section) of every value of the shipped study files."""
    out = []
    for kind, path in STUDY_FILES.items():
        data = yaml.safe_load(path.read_text())
        out += [(kind, leaf) for leaf in leaves(section(data, kind))
                if not (kind == "scenario" and set(leaf) & set(FAULT_FIELDS))]
    rate = yaml.safe_load(STUDY_FILES["controller"].read_text())
    return out + [("rate", leaf) for leaf in leaves(section(rate, "rate"))]


def _edited(kind: str, leaf: tuple[str, ...], folder: Path, edit) -> dict[str, Path]:
    """The study's files (and the simulator file) with ``edit(mapping, key)`` applied to
    the leaf in a copy of its file (URDF paths made absolute, so the copy loads from
    ``folder``; a tree the file leaves to its schema added)."""
    files = dict(ALL_FILES)
    owner = "controller" if kind == "rate" else kind
    data = yaml.safe_load(files[owner].read_text())
    if owner == "description":
        desc = section(data, "description")
        for arm in desc["arm_names"]:
            desc[arm]["urdf"] = str(CONFIG.parent / desc[arm]["urdf"])
    parent = section(data, kind)
    for key in leaf[:-1]:
        parent = parent.setdefault(key, {})
    edit(parent, leaf[-1])
    files[owner] = _write(data, folder / files[owner].name)
    return files


def _gain_set(kind: str, leaf: tuple[str, ...]) -> str | None:
    """The gain set a leaf belongs to (a study reads only the set it runs)."""
    return leaf[1] if kind == "controller" and leaf[0] == "gains" else None


@pytest.mark.parametrize("kind, leaf", study_leaves(),
                         ids=lambda v: ".".join(v) if isinstance(v, tuple) else v)
def test_every_value_of_a_study_is_required_and_named_when_missing(tmp_path, kind, leaf):
    """Nothing a study is made of falls back to a default in code: without it, loading
    the study is an error naming the copy of the file and the field."""
    files = _edited(kind, leaf, tmp_path, lambda parent, key: parent.pop(key))
    with pytest.raises(ConfigError) as info:
        load_spec(files["scenario"], files["description"], files["controller"],
                  gain_set=_gain_set(kind, leaf))
    owner = "controller" if kind == "rate" else kind
    assert info.value.source == str(files[owner])
    assert info.value.field == SECTIONS[kind][1] + ".".join(leaf)
    assert "missing" in info.value.message


# -- a value changed in a file reaches the same field headless and in each node ---------

#: The values whose one default is a schema in code: the controller parameter trees they
#: fill and the schema, and the simulator file's settings.
SCHEMA_TREES = {("direction",): DirectionConfig, ("reentry",): ReentryConfig}
#: How a changed value is made: numbers (the largest of a list) scaled by this, ...
SCALE = 0.9
#: ... a phase's start moved later by this factor (earlier would overlap the phase
#: before), or to this time (s) from 0; a list of zeros (a base pose) gets this first.
LATER = 1.1
FIRST_START_S = 0.5
FROM_ZERO = 0.1
#: Another valid value of each string value (a law, a set, a mode, a policy, a frame).
OTHER = {"law": "ssmc", "gain_set": "paper", "direction_mode": "paper",
         "coupling": "chain", "position": "ignore", "velocity": "ignore",
         "safe_action": "brake", "tool_frame": "link3"}
#: Divergence limits no run keeps: an error of a millionth of a degree is lost within
#: a few periods of the start (at rest on the reference).
STRICT_ERROR_DEG = 1e-6
STRICT_LOST_BY_S = 0.05
#: Fields of StudySpec that the walk reaches through the files they are read from (the
#: rest: the files' paths, what is built from them, and the command line's overrides).
WALKED = {"description", "timeline", "controller", "simulator"}
DERIVED = {"description_file", "scenario_file", "controller_file", "simulator_file", "model",
           "phases", "description_parameters", "scenario_parameters", "controller_parameters",
           "gain_set", "direction_mode", "limits"}


def spec_leaves() -> list[tuple[str, tuple[str, ...]]]:
    """(file kind, path in its section) of every value a StudySpec is made of: each value
    of the shipped files, and each field of the schemas that own the rest."""
    out = [(kind, leaf) for kind, path in STUDY_FILES.items()
           for leaf in leaves(section(yaml.safe_load(path.read_text()), kind))]
    out.append(("rate", (RATE_PARAMETER,)))
    out += [("controller", (*tree, f.name)) for tree, schema in SCHEMA_TREES.items()
            for f in dataclasses.fields(schema) if f.name != "mode"]
    out.append(("controller", ("nussbaum_zeta_limit",)))
    out += [("simulator", (f.name,)) for f in SETTINGS]
    return out


def _changed(value: Any, key: str) -> Any:
    """Another valid value for ``value`` found under ``key``."""
    if isinstance(value, str):
        return OTHER[key]
    if isinstance(value, list):
        if all(isinstance(v, str) for v in value):  # the arm names: stacked the other way
            return value[::-1]
        i = max(range(len(value)), key=lambda k: abs(value[k]))
        return [(v * SCALE or FROM_ZERO) if k == i else v for k, v in enumerate(value)]
    if key == "t_start_s":
        return value * LATER if value else FIRST_START_S
    return value * SCALE


class Views:
    """What every consumer of a spec built from it, aspect by aspect: the spec itself,
    the headless runner's plant and law, and the three nodes of the graph, each started
    in this process from the spec's node parameters (as run_in_process starts them)."""

    def __init__(self, spec: StudySpec, folder: Path) -> None:
        law_name = spec.controller.law
        plant, law = HeadlessRunner().build(spec, law_name)
        path = write_parameter_file(spec.node_parameters(), folder / "parameters.yaml")
        nodes = []
        try:
            for node_class in (SimulatorNode, ControllerNode, ScenarioNode):
                nodes.append(node_class(cli_args=params_file_args(path)))
            sim, ctl, scn = nodes
            config = spec.law_config(law_name)
            self.seen = {
                "spec": {
                    "description": spec.description, "plant": _inertias(spec.plant_model()),
                    "substep_s": spec.simulator.substep_s, "rate_hz": spec.rate_hz,
                    "period_ns": period_ns_of(spec.rate_hz), "dt_s": config.dt_s,
                    "law": config.law, "gain_set": config.gain_set, "gains": config.gains,
                    "reentry": config.reentry, "reference": spec.timeline.reference,
                    "start_pose": spec.timeline.reference.evaluate(0.0)[0],
                    "timeline": spec.timeline, "settings": spec.simulator,
                    "safe": spec.simulator.safe},
                "headless": {
                    "description": plant.arms.description, "plant": _inertias(plant.arms),
                    "substep_s": plant.substep_s, "nominal": law.arms.description,
                    "dt_s": law.dt_s, "law": law.name, "gains": law.gains},
                "simulator node": {
                    "description": sim.core.plant.arms.description,
                    "plant": _inertias(sim.core.plant.arms),
                    "substep_s": sim.core.plant.substep_s, "rate_hz": sim.params["rate_hz"],
                    "period_ns": sim.core.period_ns, "start_pose": sim.core.plant.q_rad,
                    "settings": SimulatorSettings(**{f.name: sim.params[f.name]
                                                     for f in SETTINGS}),
                    "safe": sim.core.safe.settings},
                "controller node": {
                    "description": ctl.law.arms.description, "nominal": ctl.law.arms.description,
                    "rate_hz": ctl.config.rate_hz, "period_ns": ctl.core.period_ns,
                    "dt_s": ctl.law.dt_s, "law": ctl.law.name, "gain_set": ctl.config.gain_set,
                    "gains": ctl.law.gains, "reentry": ctl.core.reentry,
                    "reference": ctl.core.reference},
                "scenario node": {"timeline": scn.timeline, "joints": scn.joints,
                                  "arms": scn.arms, "masses": scn._default_mass_scale},
            }
        finally:
            for node in nodes:
                node.destroy_node()
        self.seen["spec"].update(joints=spec.model.joint_names, arms=spec.description.arm_names,
                                 masses=[a.plant_mass_scale for a in spec.description.arms],
                                 nominal=spec.model.description)
        self.plain = {who: {k: plain(v) for k, v in seen.items()}
                      for who, seen in self.seen.items()}

    def aspects(self) -> dict[str, dict[str, Any]]:
        """aspect -> consumer -> what it holds."""
        out: dict[str, dict[str, Any]] = {}
        for who, seen in self.plain.items():
            for aspect, value in seen.items():
                out.setdefault(aspect, {})[who] = value
        return out


def _inertias(arms) -> list[list[float]]:
    """Each body's mass, centre of mass and rotational inertia in a Pinocchio model."""
    return [[i.mass, *i.lever, *i.inertia.flatten()] for i in arms.model.inertias]


def plain(value: Any) -> Any:
    """Dataclasses, arrays, tuples, paths and NaN as dicts, lists and strings (without the
    `source` every config names in its errors: a file for the spec, a node's parameters
    for a node)."""
    if dataclasses.is_dataclass(value):
        return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)
                if f.name != "source"}
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, float) and math.isnan(value):
        return "nan"  # "not set" (a mass scale): equal to itself, unlike NaN
    return value


@pytest.fixture(scope="module")
def rclpy_domain():
    """rclpy on a private domain for the whole walk: its nodes are only built."""
    domain, fd = claim_domain_id()
    rclpy.init(args=[], domain_id=domain)
    try:
        yield domain
    finally:
        rclpy.try_shutdown()
        release_domain_id(fd)


@pytest.fixture(scope="module")
def baseline(rclpy_domain, tmp_path_factory) -> Callable[[str | None], Views]:
    """baseline(gain set): the views of the shipped files, running that gain set (None:
    the file's), each built once."""
    built: dict[str | None, Views] = {}

    def views(gain_set: str | None) -> Views:
        if gain_set not in built:
            folder = tmp_path_factory.mktemp("baseline")
            files = _edited("controller", ("gain_set",), folder,
                            lambda parent, key: parent.update({key: gain_set or parent[key]}))
            built[gain_set] = Views(load_spec(*_files(files), simulator=files["simulator"]),
                                    folder)
        return built[gain_set]

    return views


def _files(files: dict[str, Path]) -> tuple:
    """load_spec's positional files."""
    return files["scenario"], files["description"], files["controller"]


def test_the_walk_covers_every_field_of_the_spec():
    """A field added to StudySpec must be walked below, or named as derived."""
    assert {f.name for f in dataclasses.fields(StudySpec)} == WALKED | DERIVED


def _schema_default(kind: str, leaf: tuple[str, ...]) -> Any:
    """The default of a schema-owned value the shipped file does not list (None: owned by
    the file)."""
    if kind == "simulator":
        return getattr(SimulatorSettings(), leaf[0])
    if kind == "controller" and leaf[:-1] in SCHEMA_TREES:
        schema = SCHEMA_TREES[leaf[:-1]]
        return getattr(schema(mode="robust") if schema is DirectionConfig else schema(),
                       leaf[-1])
    if kind == "controller" and leaf == ("nussbaum_zeta_limit",):
        return ZETA_LIMIT
    return None


@pytest.mark.parametrize("kind, leaf", spec_leaves(),
                         ids=lambda v: ".".join(v) if isinstance(v, tuple) else v)
def test_a_value_changed_in_a_file_reaches_every_consumer_alike(baseline, tmp_path, kind,
                                                                 leaf):
    """Change one value in a copy of the file that owns it (a schema-owned value: add it,
    changed, to the file that may list it) and load the study: every consumer holding
    that aspect holds the same new value, headless and in each node."""
    default = _schema_default(kind, leaf)

    def change(parent: dict, key: str) -> None:
        if key not in ("urdf", "joint_prefix"):  # these two: below
            parent[key] = _changed(parent.get(key, default), key)

    files = _edited(kind, leaf, tmp_path, change)
    gain_set = _gain_set(kind, leaf)  # a gain set's value reaches only a run of that set
    if gain_set:
        data = yaml.safe_load(files["controller"].read_text())
        section(data, "controller")["gain_set"] = gain_set
        files["controller"] = _write(data, files["controller"])
    if kind == "description" and leaf[-1] == "joint_prefix":  # the scenario names joints
        prefix = section(yaml.safe_load(STUDY_FILES["description"].read_text()),
                         "description")[leaf[0]]["joint_prefix"]
        data = yaml.safe_load(files["description"].read_text())
        section(data, "description")[leaf[0]]["joint_prefix"] = f"{leaf[0]}_renamed_"
        files["description"] = _write(data, files["description"])
        renamed = files["scenario"].read_text().replace(prefix, f"{leaf[0]}_renamed_")
        files["scenario"] = tmp_path / "study_renamed.yaml"
        files["scenario"].write_text(renamed)
    if kind == "description" and leaf[-1] == "urdf":  # the same arm from another file
        copy = tmp_path / "urdf" / "copy.urdf"
        copy.parent.mkdir()
        copy.write_text((CONFIG.parent / "urdf" / "rrr_arm.urdf").read_text())
        data = yaml.safe_load(files["description"].read_text())
        section(data, "description")[leaf[0]]["urdf"] = str(copy)
        files["description"] = _write(data, files["description"])
    views = Views(load_spec(*_files(files), simulator=files["simulator"]), tmp_path)
    before = baseline(gain_set).aspects()
    changed = []
    for aspect, held in views.aspects().items():
        values = list(held.values())
        assert all(v == values[0] for v in values), (aspect, {w: v for w, v in held.items()
                                                              if v != values[0]})
        if values[0] != next(iter(before[aspect].values())):
            changed.append(aspect)
    assert changed, f"{kind} {'.'.join(leaf)} reached no consumer"


def test_the_divergence_limits_are_the_spec_s_headless_and_over_the_graph(rclpy_domain):
    """The headless runner and the graph's collector judge a run lost by the spec's
    limits (each took DivergenceLimits() of its own)."""
    strict = DivergenceLimits(max_abs_error_deg=STRICT_ERROR_DEG)
    spec = dataclasses.replace(load_spec(), limits=strict)
    collector = StudyCollector(spec)
    try:
        assert collector.limits == strict
    finally:
        collector.node.destroy_node()
    run = HeadlessRunner().run(spec, spec.controller.law)
    assert run.diverged_at_s is not None and run.diverged_at_s <= STRICT_LOST_BY_S


@pytest.mark.parametrize("path", [CONFIG / "controller.yaml", CONFIG / "controller_ur5.yaml",
                                  CONFIG / "simulator.yaml"], ids=lambda p: p.name)
def test_a_shipped_file_repeats_no_default_of_a_schema(path):
    """A value a schema owns is listed in a shipped file only to change it: a copy of the
    default is a second owner that drifts (config/simulator.yaml repeated every simulator
    default, config/controller.yaml the direction estimator's)."""
    data = yaml.safe_load(path.read_text())
    kind = "simulator" if "simulator" in data else "controller"
    repeated = [".".join(leaf) for leaf in leaves(section(data, kind))
                if _schema_default(kind, leaf) is not None
                and _lookup(section(data, kind), leaf) == _schema_default(kind, leaf)]
    assert not repeated, f"{path.name} repeats the schema's defaults of {repeated}"


def _lookup(tree: dict, leaf: tuple[str, ...]) -> Any:
    for key in leaf:
        tree = tree[key]
    return tree


#: An effort limit (N*m) the paper's reference needs more than (joint 2 holds ~9 N*m of
#: gravity), and a run of that reference long enough to meet it.
LOW_EFFORT_NM = 5.0
SHORT_RUN_S = 2.0


def test_saturation_is_measured_at_the_urdf_s_effort_limit(tmp_path):
    """The saturation metrics took the paper's 100 N*m whatever the URDF said: an arm
    held at a 5 N*m limit for seconds reported no saturation at all."""
    urdf = tmp_path / "urdf" / "weak_arm.urdf"
    urdf.parent.mkdir()
    urdf.write_text((CONFIG.parent / "urdf" / "rrr_arm.urdf").read_text().replace(
        'effort="100.0"', f'effort="{LOW_EFFORT_NM}"'))
    files = _edited("description", ("arm_names",), tmp_path, lambda parent, key: None)
    data = yaml.safe_load(files["description"].read_text())
    desc = section(data, "description")
    for arm in desc["arm_names"]:
        desc[arm]["urdf"] = str(urdf)
    _write(data, files["description"])
    data = yaml.safe_load(files["scenario"].read_text())
    scenario = section(data, "scenario")
    scenario["duration_s"] = SHORT_RUN_S
    scenario["phases"] = {"short": {"t_start_s": 0.0, "t_end_s": SHORT_RUN_S}}
    spec = load_spec(_write(data, tmp_path / "short.yaml"), files["description"])
    run = HeadlessRunner().run(spec, spec.controller.law)
    assert np.max(np.abs(run.torque_nm)) == LOW_EFFORT_NM  # it does saturate
    (phase,) = law_metrics(run, spec)["phases"]
    assert phase["saturation_max_s"] > 0.0


#: A control rate (Hz) at which the default hold is unstable (spectral radius 25).
SLOW_RATE_HZ = 10.0


@pytest.mark.parametrize("settings, field, needle", [
    ({"substep": 1e-3}, "substep", "unknown simulator setting"),
    ({"substep_s": 0.0}, "substep_s", "must be >="),
    ({"safe_action": "float"}, "safe_action", "must be one of hold, brake, zero"),
    ({"hold_kp_nm_rad": "stiff"}, "hold_kp_nm_rad", "expected a number"),
], ids=["unknown", "range", "policy", "type"])
def test_a_bad_simulator_file_is_named(tmp_path, settings, field, needle):
    files = _edited("simulator", ("substep_s",), tmp_path,
                    lambda parent, key: parent.update(settings))
    with pytest.raises(ConfigError) as info:
        load_spec(*_files(files), simulator=files["simulator"])
    assert (info.value.source, info.value.field) == (str(files["simulator"]), field)
    assert needle in info.value.message


def test_a_hold_the_rate_cannot_keep_stable_is_refused_before_any_run(tmp_path):
    """As the simulator node refuses it at start-up: the spec serves both runners."""
    files = _edited("rate", (RATE_PARAMETER,), tmp_path,
                    lambda parent, key: parent.update({key: SLOW_RATE_HZ}))
    with pytest.raises(ConfigError) as info:
        load_spec(*_files(files), simulator=files["simulator"])
    assert info.value.source == str(files["simulator"])
    assert f"rate_hz = {SLOW_RATE_HZ:g}" in info.value.message
