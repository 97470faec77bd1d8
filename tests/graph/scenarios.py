"""Short scenario files for graph tests, written from the shipped study's structure."""

from __future__ import annotations

from pathlib import Path

SHORT = """
scenario:
  ros__parameters:
    duration_s: {duration}
    reference:
      offset_deg: [90.0, 0.0, 0.0]
      amplitude_deg: [30.0, 30.0, 30.0]
      frequency_hz: [0.1, 0.1, 0.1]
    defaults:
      friction:
        default: {{viscous_nm_s_rad: 0.2, coulomb_nm: 0.3, epsilon_rad_s: 0.01}}
    phases:
      nominal:
        t_start_s: 0.0
        t_end_s: {t1}
      external_force:
        t_start_s: {t1}
        t_end_s: {t2}
        wrench:
          arm2: {{force_n: [0.0, 0.0, 10.0]}}
      arm1_joint1_reversed:
        t_start_s: {t2}
        t_end_s: {duration}
        direction:
          arm1_joint1: -1.0
"""


def short_scenario(folder: Path, duration_s: float = 6.0) -> Path:
    """nominal, a 10 N push, then a reversed actuator: every fault kind in a few seconds."""
    path = folder / "short_scenario.yaml"
    third = duration_s / 3.0
    path.write_text(SHORT.format(duration=duration_s, t1=third, t2=2 * third))
    return path
