"""A sweep's configuration: what a case draws and how it is scored (config/sweep.yaml),
read and checked once; an error names the file and the field."""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from typing import Any

from dualarm_msgs_util.config import (
    ConfigError,
    Fields,
    node_parameters,
    resolve_path,
)
from dualarm_sim.scenario import MAX_MASS_SCALE, MAX_TOOL_FORCE_N, MIN_MASS_SCALE

DEFAULT_CONFIG = "config/sweep.yaml"
#: The parameter file's node name.
NODE_NAME = "sweep"
KINDS = ("restore", "swap", "cumulative", "none")


@dataclass(frozen=True)
class Goals:
    recovery_s: float
    peak_deg: float
    saturation_s: float
    band_margin_deg: float


@dataclass(frozen=True)
class SweepConfig:
    """What a case draws and how it is scored (config/sweep.yaml)."""

    duration_s: float
    description_file: str
    controller_file: str
    reference: dict
    friction: dict
    kind_choices: tuple[str, ...]
    joint_count_choices: tuple[int, ...]
    fault_gain_choices: tuple[float, ...]
    first_fault_s: tuple[float, float]
    second_fault_after_s: tuple[float, float]
    mass_probability: float
    mass_scale: tuple[float, float]
    force_probability: float
    force_magnitude_n: tuple[float, float]
    force_onset_s: tuple[float, float]
    goals: Goals
    source: str = DEFAULT_CONFIG


@functools.lru_cache(maxsize=8)
def load_sweep_config(path: str | os.PathLike[str] | None = None) -> SweepConfig:
    """Read and check a sweep file; an error names the file and the field."""
    resolved = resolve_path(path or DEFAULT_CONFIG)
    return sweep_config_from_parameters(node_parameters(resolved, NODE_NAME), str(resolved))


def sweep_config_from_parameters(params: dict[str, Any], source: str) -> SweepConfig:
    f = Fields(params, source)
    duration = f.number("duration_s", strictly_positive=True)
    kinds = tuple(f.strings("kind_choices"))
    for i, kind in enumerate(kinds):
        if kind not in KINDS:
            raise ConfigError(source, f"kind_choices[{i}]",
                              f"unknown kind '{kind}' (known: {', '.join(KINDS)})")
    if not kinds:
        raise f.error("kind_choices", "give at least one kind")
    counts = _choices(f, "joint_count_choices", low=1.0)
    for i, c in enumerate(counts):
        if c != int(c):
            raise ConfigError(source, f"joint_count_choices[{i}]",
                              f"expected a whole number of joints, got {c:g}")
    gains = _choices(f, "fault_gain_choices", low=-1.0, high=1.0)
    for i, g in enumerate(gains):
        if g == 0.0:
            raise ConfigError(source, f"fault_gain_choices[{i}]",
                              "a zero gain leaves the joint uncontrollable")
    first = _range(f, "first_fault_s", low=0.0)
    if first[0] <= 0.0:
        raise f.error("first_fault_s", "the first fault must come after t = 0")
    after = _range(f, "second_fault_after_s", low=0.0)
    if after[0] <= 0.0:
        raise f.error("second_fault_after_s", "the second fault must come after the first")
    if first[1] + after[1] >= duration:
        raise f.error("second_fault_after_s",
                      f"first_fault_s[1] + second_fault_after_s[1] = {first[1] + after[1]:g} s"
                      f" must end before duration_s ({duration:g} s)")
    mass, force, goals = f.sub("mass", required=True), f.sub("force", required=True), \
        f.sub("goals", required=True)
    onset = _range(force, "onset_s", low=0.0)
    if onset[1] > first[0]:
        raise force.error("onset_s", f"the force must be on before the first fault "
                                     f"(first_fault_s[0] = {first[0]:g} s)")
    friction = f.sub("friction", required=True).data
    return SweepConfig(
        duration_s=duration,
        description_file=f.string("description_file"),
        controller_file=f.string("controller_file"),
        reference=dict(f.sub("reference", required=True).data),
        friction=dict(friction),
        kind_choices=kinds,
        joint_count_choices=tuple(int(c) for c in counts),
        fault_gain_choices=tuple(gains),
        first_fault_s=first,
        second_fault_after_s=after,
        mass_probability=mass.number("probability", low=0.0, high=1.0),
        mass_scale=_range(mass, "scale", low=MIN_MASS_SCALE, high=MAX_MASS_SCALE),
        force_probability=force.number("probability", low=0.0, high=1.0),
        force_magnitude_n=_range(force, "magnitude_n", low=0.0, high=MAX_TOOL_FORCE_N),
        force_onset_s=onset,
        goals=Goals(
            recovery_s=goals.number("recovery_s", strictly_positive=True),
            peak_deg=goals.number("peak_deg", strictly_positive=True),
            saturation_s=goals.number("saturation_s", low=0.0),
            band_margin_deg=goals.number("band_margin_deg", low=0.0),
        ),
        source=source,
    )


def _choices(f: Fields, key: str, low: float, high: float | None = None) -> list[float]:
    values = f.numbers(key, low=low)
    if not values:
        raise f.error(key, "give at least one value")
    if high is not None:
        for i, v in enumerate(values):
            if v > high:
                raise ConfigError(f.source, f"{f.field(key)}[{i}]", f"must be <= {high:g}, "
                                                                    f"got {v:g}")
    return values


def _range(f: Fields, key: str, low: float, high: float | None = None) -> tuple[float, float]:
    lo, hi = f.numbers(key, length=2, low=low)
    if hi < lo:
        raise f.error(key, f"expected [low, high] with low <= high, got [{lo:g}, {hi:g}]")
    if high is not None and hi > high:
        raise f.error(key, f"must be <= {high:g}, got {hi:g}")
    return lo, hi

