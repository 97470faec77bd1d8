"""One owner per value (#19 item 3): every value a run uses is read from where it is
owned, and a missing required one is an error naming the file and the field."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import yaml

from dualarm_controller.gains import load_controller_config
from dualarm_msgs_util.config import RATE_PARAMETER, WILDCARD_NODE, ConfigError
from dualarm_study.spec import load_spec

from ..conftest import CONFIG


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
            "controller": (("controller",), ""), "rate": ((WILDCARD_NODE,), f"{WILDCARD_NODE}.")}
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
    """The study's files with ``edit(mapping, key)`` applied to the leaf in a copy of its
    file (URDF paths made absolute, so the copy loads from ``folder``)."""
    files = dict(STUDY_FILES)
    owner = "controller" if kind == "rate" else kind
    data = yaml.safe_load(files[owner].read_text())
    if owner == "description":
        desc = section(data, "description")
        for arm in desc["arm_names"]:
            desc[arm]["urdf"] = str(CONFIG.parent / desc[arm]["urdf"])
    parent = section(data, kind)
    for key in leaf[:-1]:
        parent = parent[key]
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
