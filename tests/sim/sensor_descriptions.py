"""Description files with a `sensors` block, for the sensor tests here and over the
graph (tests/graph/test_graph_study.py)."""

from __future__ import annotations

from pathlib import Path

import yaml

from ..conftest import CONFIG, REPO

#: The issue's example block, verbatim.
ISSUE_BLOCK = """
seed: 7
default:
  encoder_counts_per_rev: 131072    # 17 bit
  position_noise_rad: 0.0
  velocity: difference              # or: plant (true dq + noise)
  velocity_noise_rad_s: 0.0
  measurement_delay_periods: 1
  actuation_delay_periods: 1
arm1_joint2: {position_noise_rad: 1.0e-4}
"""


def sensor_description(folder: Path, sensors: dict | None, name: str = "dualarm.yaml") -> Path:
    """config/dualarm.yaml with this `sensors` block (None: none), URDFs by absolute path."""
    data = yaml.safe_load((CONFIG / "dualarm.yaml").read_text())
    desc = data["/**"]["ros__parameters"]["description"]
    for arm in desc["arm_names"]:
        desc[arm]["urdf"] = str(REPO / desc[arm]["urdf"])
    if sensors is not None:
        desc["sensors"] = sensors
    path = folder / name
    path.write_text(yaml.safe_dump(data))
    return path


#: The issue's block with the noise of its middle row.
NOISY = {**yaml.safe_load(ISSUE_BLOCK)}
NOISY["default"] = {**NOISY["default"], "position_noise_rad": 1e-4, "velocity_noise_rad_s": 5e-3}
