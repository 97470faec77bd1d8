"""Short scenario files for graph tests, written from the shipped study's structure."""

from __future__ import annotations

from pathlib import Path

from ..conftest import CONFIG

#: The shipped study's reference and friction; each scenario below adds its phases.
HEAD = """
/**:
  ros__parameters:
    scenario:
      duration_s: {duration}
      reference:
        offset_deg: [90.0, 0.0, 0.0]
        amplitude_deg: [30.0, 30.0, 30.0]
        frequency_hz: [0.1, 0.1, 0.1]
      defaults:
        friction:
          default: {{viscous_nm_s_rad: 0.2, coulomb_nm: 0.3, epsilon_rad_s: 0.01}}
      phases:
"""

SHORT = HEAD + """        nominal:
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


NO_REVERSAL = HEAD + """        nominal: {{t_start_s: 0.0, t_end_s: {t1}}}
        external_force:
          t_start_s: {t1}
          t_end_s: {duration}
          wrench:
            arm2: {{force_n: [0.0, 0.0, 10.0]}}
"""


def no_reversal_scenario(folder: Path, duration_s: float = 3.0) -> Path:
    """Nominal, then a 10 N push: the faults every law here survives with delayed
    sensors (a delay makes the direction estimator see reversals; docs/sensors.md)."""
    path = folder / "no_reversal.yaml"
    path.write_text(NO_REVERSAL.format(duration=duration_s, t1=duration_s / 2))
    return path


def paper_first_phase(folder: Path, duration_s: float = 0.5, friction: str | None = None) -> Path:
    """The shipped study cut to its nominal phase, ``duration_s`` long; ``friction``
    (a YAML mapping) replaces its default friction."""
    text = (CONFIG / "study_paper.yaml").read_text()
    text = text[: text.index("        p2_external_force:")]
    text = text.replace("duration_s: 40.0", f"duration_s: {duration_s}").replace(
        "t_end_s: 10.0", f"t_end_s: {duration_s}")
    if friction is not None:
        text = text.replace(
            "default: {viscous_nm_s_rad: 0.2, coulomb_nm: 0.3, epsilon_rad_s: 0.01}",
            f"default: {friction}")
    path = folder / "paper_first_phase.yaml"
    path.write_text(text)
    return path


def many_phases_scenario(folder: Path, phases: int = 60, length_s: float = 0.02,
                         every_s: float = 0.04) -> Path:
    """`phases` phases of `length_s`, one every `every_s`, each reversing arm1_joint1, with
    the defaults between them: a schedule of 2 * phases messages (more than the 100 that
    /scenario/faults keeps for a late joiner at 60 phases), `phases * every_s` long."""
    body = "".join(
        f"        p{k:03d}:\n"
        f"          t_start_s: {k * every_s:.6f}\n"
        f"          t_end_s: {k * every_s + length_s:.6f}\n"
        f"          direction: {{arm1_joint1: -1.0}}\n" for k in range(phases))
    path = folder / "many_phases.yaml"
    path.write_text(HEAD.format(duration=f"{phases * every_s:.6f}") + body)
    return path
