"""The reference trajectory the arms follow: the scenario's `reference` block.

Both sides need it and nothing else of the scenario: the controller tracks it, the
simulator starts the arms at rest on its value at t = 0. The fault timeline around it
is the simulator's (dualarm_sim.scenario). Pure: no middleware.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dualarm_msgs_util.config import ConfigError, Fields, per_joint

#: The parameter tree a scenario comes in (`scenario.*`, under `/**` of a scenario file),
#: the reference at `scenario.reference`.
SCENARIO_TREE = "scenario"
REFERENCE_KEY = "reference"


@dataclass(frozen=True)
class Reference:
    """q_d = offset + amplitude sin(2 pi f t) per joint, the same for every arm."""

    offset_rad: np.ndarray
    amplitude_rad: np.ndarray
    omega_rad_s: np.ndarray
    n_arms: int

    def evaluate(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q_d rad, dq_d rad/s, ddq_d rad/s^2), stacked for all arms."""
        wt = self.omega_rad_s * t_s
        s, c = np.sin(wt), np.cos(wt)
        q = self.offset_rad + self.amplitude_rad * s
        dq = self.amplitude_rad * self.omega_rad_s * c
        ddq = -self.amplitude_rad * self.omega_rad_s**2 * s
        return q, dq, ddq



def reference_from_fields(f: Fields, n: int, n_arms: int) -> Reference:
    """The `reference` mapping of a scenario for K = n_arms arms of n joints: offset_deg,
    amplitude_deg and frequency_hz, each 1 or n values (repeated on every arm)."""
    def vec(key: str) -> np.ndarray:
        values = f.numbers(key, allowed_lengths=(1, n) if n > 1 else (1,))
        return np.array(per_joint(values, n_arms, n, f.source, f.field(key)))

    return Reference(
        offset_rad=np.deg2rad(vec("offset_deg")),
        amplitude_rad=np.deg2rad(vec("amplitude_deg")),
        omega_rad_s=2.0 * np.pi * vec("frequency_hz"),
        n_arms=n_arms,
    )


def reference_from_parameters(params: dict[str, Any], source: str, joint_names: list[str],
                              arm_names: list[str]) -> Reference:
    """The reference of a scenario tree (the rest of the tree is not read here); errors
    name the source and the field."""
    root = Fields(params, source)
    n_arms = len(arm_names)
    if n_arms == 0 or len(joint_names) % n_arms:
        raise ConfigError(source, "", "joint names do not split evenly over the arms")
    return reference_from_fields(root.sub(REFERENCE_KEY, required=True),
                                 len(joint_names) // n_arms, n_arms)
