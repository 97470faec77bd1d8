"""The robot every run of one worker process shares: the sweep's description and
controller files read, checked and built once per process (and once more per other
direction mode asked for)."""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from dualarm_controller.gains import ControllerConfig
from dualarm_description.model import Description

from ..spec import StudySpec, load_spec
from .config import SweepConfig


@dataclass
class _Robot:
    """What every run of one worker process shares: the StudySpec of the sweep's
    description and controller files (read, checked and built once), and one more per
    other direction mode asked for."""

    spec: StudySpec
    others: dict[str, StudySpec] = field(default_factory=dict)

    @property
    def description(self) -> Description:
        return self.spec.description

    @property
    def joint_names(self) -> list[str]:
        return list(self.spec.model.joint_names)

    @property
    def arm_names(self) -> list[str]:
        return list(self.spec.description.arm_names)

    @property
    def effort_limit_nm(self) -> np.ndarray:
        return self.spec.model.effort_limit_nm

    def spec_for(self, mode: str) -> StudySpec:
        """The spec with direction mode `mode`."""
        if mode == self.spec.controller.gains.direction.mode:
            return self.spec
        if mode not in self.others:
            self.others[mode] = load_spec(description=self.spec.description_file,
                                          controller=self.spec.controller_file,
                                          direction_mode=mode)
        return self.others[mode]

    def controller(self, law: str, mode: str) -> ControllerConfig:
        return self.spec_for(mode).law_config(law)


@functools.lru_cache(maxsize=4)
def _robot(description_file: str, controller_file: str) -> _Robot:
    return _Robot(load_spec(description=description_file, controller=controller_file))


def robot_of(config: SweepConfig) -> _Robot:
    return _robot(config.description_file, config.controller_file)

