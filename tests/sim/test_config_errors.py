"""Bad configuration gives an error naming the file, the phase and the field."""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import pytest
import yaml

from dualarm_controller.gains import load_controller_config
from dualarm_description.model import build_model, load_description
from dualarm_msgs_util.config import ConfigError
from dualarm_sim.scenario import MAX_PHASES, load_timeline

from ..conftest import CONFIG

JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
ARMS = ["arm1", "arm2"]

SCENARIO = """
scenario:
  ros__parameters:
    duration_s: 20.0
    reference: {{offset_deg: [90.0, 0.0, 0.0], amplitude_deg: [30.0], frequency_hz: [0.1]}}
    phases:
      first:
        t_start_s: 0.0
        t_end_s: 10.0
      second:
        t_start_s: {second_start}
        t_end_s: 20.0
{second_body}
"""


def _scenario(tmp_path: Path, second_start: str = "10.0", body: str = "") -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(SCENARIO.format(second_start=second_start,
                                    second_body=textwrap.indent(body, " " * 8)))
    return path


def _error(tmp_path: Path, **kwargs) -> ConfigError:
    with pytest.raises(ConfigError) as info:
        load_timeline(_scenario(tmp_path, **kwargs), JOINTS, ARMS)
    return info.value


def test_the_shipped_scenarios_load():
    for name in ("study_paper.yaml", "study_cumulative.yaml"):
        timeline = load_timeline(CONFIG / name, JOINTS, ARMS)
        assert [p.t_start_s for p in timeline.phases] == [0.0, 10.0, 20.0, 30.0]


def test_unknown_joint_is_named(tmp_path):
    err = _error(tmp_path, body="direction:\n  arm3_joint1: -1.0\n")
    assert err.field == "phases.second.direction.arm3_joint1"
    assert "unknown joint" in err.message and str(tmp_path) in str(err)


def test_unknown_arm_in_a_wrench_is_named(tmp_path):
    err = _error(tmp_path, body="wrench:\n  left: {force_n: [0.0, 0.0, 1.0]}\n")
    assert err.field == "phases.second.wrench.left"


def test_overlapping_phases_are_rejected(tmp_path):
    err = _error(tmp_path, second_start="9.5")
    assert err.field == "phases.second.t_start_s"
    assert "overlaps phase 'first'" in err.message


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf"])
def test_non_finite_numbers_are_rejected(tmp_path, value):
    err = _error(tmp_path, body=f"direction:\n  arm1_joint2: {value}\n")
    assert err.field == "phases.second.direction.arm1_joint2"
    assert "finite" in err.message


@pytest.mark.parametrize("value", ["-1.0e-300", "0.009", "-0.0099"])
def test_a_direction_gain_too_small_to_control_is_refused(tmp_path, value):
    err = _error(tmp_path, body=f"direction:\n  arm1_joint2: {value}\n")
    assert err.field == "phases.second.direction.arm1_joint2"
    assert "below 0.01: the joint is practically uncontrollable" in err.message


def test_the_smallest_direction_gain_is_taken(tmp_path):
    timeline = load_timeline(_scenario(tmp_path, body="direction:\n  arm1_joint2: -0.01\n"),
                             JOINTS, ARMS)
    assert timeline.phases[1].faults.direction_gain[1] == -0.01


def test_wrong_vector_length_is_named(tmp_path):
    err = _error(tmp_path, body="wrench:\n  arm2: {force_n: [0.0, 10.0]}\n")
    assert err.field == "phases.second.wrench.arm2.force_n"
    assert "expected 3 numbers" in err.message


@pytest.mark.parametrize("field, value, why", [
    ("torque_nm", "[1.0e160, 0.0, 0.0]", "beyond 1000 N*m"),
    ("torque_nm", "[800.0, 0.0, 800.0]", "beyond 1000 N*m"),
    ("force_n", "[0.0, 0.0, 1500.0]", "beyond 1000 N"),
])
def test_a_tool_wrench_beyond_its_bound_is_refused(tmp_path, field, value, why):
    """1e160 N*m was taken: the headless study ended with inf in its metrics, the graph's
    joints hit their stops."""
    err = _error(tmp_path, body=f"wrench:\n  arm2: {{{field}: {value}}}\n")
    assert err.field == f"phases.second.wrench.arm2.{field}" and why in err.message


def test_more_phases_than_a_schedule_carries_are_refused(tmp_path):
    """10,000 phases were taken: the headless study ran them, the graph's simulator waited
    for a schedule it never completed."""
    phases = "".join(f"    p{k}: {{t_start_s: {k * 0.01:.2f}, t_end_s: {k * 0.01 + 0.005:.3f}}}\n"
                     for k in range(MAX_PHASES + 1))
    path = tmp_path / "long.yaml"
    path.write_text(f"scenario:\n  ros__parameters:\n    duration_s: 20.0\n    reference: "
                    "{offset_deg: [0.0], amplitude_deg: [1.0], frequency_hz: [0.1]}\n"
                    f"    phases:\n{textwrap.indent(phases, '  ')}")
    with pytest.raises(ConfigError) as info:
        load_timeline(path, JOINTS, ARMS)
    assert info.value.source == str(path) and info.value.field == "phases"
    assert f"a scenario has at most {MAX_PHASES}" in info.value.message
    path.write_text(path.read_text().replace(f"    p{MAX_PHASES}: ", "    # "))
    assert len(load_timeline(path, JOINTS, ARMS).phases) == MAX_PHASES


def test_unknown_phase_field_is_named(tmp_path):
    err = _error(tmp_path, body="directions:\n  arm1_joint1: -1.0\n")
    assert err.field == "phases.second.directions"


def test_missing_file_is_named(tmp_path):
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError) as info:
        load_timeline(missing, JOINTS, ARMS)
    assert info.value.source == str(missing) and "not found" in info.value.message


def test_a_file_that_is_not_utf8_is_named(tmp_path):
    """It raised the codec's UnicodeDecodeError, naming no file."""
    path = tmp_path / "latin1.yaml"
    path.write_bytes("# gewählt\nscenario: {}\n".encode("latin-1"))
    with pytest.raises(ConfigError) as info:
        load_timeline(path, JOINTS, ARMS)
    assert info.value.source == str(path) and "not UTF-8" in info.value.message


def test_yaml_syntax_error_names_the_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("scenario:\n  ros__parameters:\n    duration_s: [1.0\n")
    with pytest.raises(ConfigError) as info:
        load_timeline(path, JOINTS, ARMS)
    assert info.value.field.startswith("line ")


def test_unknown_gain_set_lists_the_known_ones():
    with pytest.raises(ConfigError) as info:
        load_controller_config(CONFIG / "controller.yaml", 2, 3, gain_set="fast")
    assert info.value.field == "gains.fast" and "paper" in info.value.message


def test_wrong_gain_count_is_named(tmp_path):
    text = (CONFIG / "controller.yaml").read_text().replace(
        "k: [3.0, 1.4, 0.8]", "k: [3.0, 1.4]", 1)
    path = tmp_path / "controller.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_controller_config(path, 2, 3, gain_set="paper")
    assert info.value.field == "gains.paper.k" and "1, 3 or 6" in info.value.message


@pytest.mark.parametrize("field, value", [("min_gain", 1.5), ("max_gain", 0.9)])
def test_direction_gain_bounds_that_cannot_hold_are_named(tmp_path, field, value):
    """0 < min_gain < 1 <= max_gain was checked only when a law was built, as a ValueError
    naming no file (a traceback once only project errors are bad input)."""
    data = yaml.safe_load((CONFIG / "controller.yaml").read_text())
    data["controller"]["ros__parameters"].setdefault("direction", {})[field] = value
    path = tmp_path / "controller.yaml"
    path.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as info:
        load_controller_config(path, 2, 3)
    assert info.value.source == str(path)
    assert info.value.field == f"direction.{field}"
    assert "0 < min_gain < 1 <= max_gain" in info.value.message


def test_a_scenario_longer_than_a_ros_stamp_holds_is_refused(tmp_path):
    """Its schedule's onsets could not be stamped: the scenario node raised a ValueError
    at start-up, naming no file."""
    path = _scenario(tmp_path, second_start="2.5e9")
    path.write_text(path.read_text().replace("duration_s: 20.0", "duration_s: 3.0e9")
                    .replace("t_end_s: 20.0", "t_end_s: 2.6e9"))
    with pytest.raises(ConfigError) as info:
        load_timeline(path, JOINTS, ARMS)
    assert info.value.field == "duration_s" and "2.14748e+09" in info.value.message


def _description_with_urdf(tmp_path: Path, urdf_text: str) -> Path:
    shutil.copytree(CONFIG, tmp_path / "config")
    (tmp_path / "urdf").mkdir()
    (tmp_path / "urdf" / "rrr_arm.urdf").write_text(urdf_text)
    return tmp_path / "config" / "dualarm.yaml"


def test_malformed_urdf_is_named(tmp_path):
    path = _description_with_urdf(tmp_path, "<robot name='x'><link name='a'>")
    with pytest.raises(ConfigError) as info:
        build_model(load_description(path))
    assert info.value.source.endswith("rrr_arm.urdf") and "malformed URDF" in info.value.message


def test_urdf_without_the_tool_frame_is_named(tmp_path):
    text = (CONFIG.parent / "urdf" / "rrr_arm.urdf").read_text().replace("tool0", "flange")
    path = _description_with_urdf(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        build_model(load_description(path))
    assert info.value.field == "description.arm1.tool_frame"


@pytest.mark.parametrize("text, value", [("1.0e1", 10.0), ("1e1", 10.0), ("100E-1", 10.0)])
def test_numbers_with_an_exponent_are_numbers(tmp_path, text, value):
    """YAML 1.1 reads 1.0e1 as a string: it was refused as "expected a number"."""
    path = _scenario(tmp_path, second_start=text)
    timeline = load_timeline(path, JOINTS, ARMS)
    assert timeline.phases[1].t_start_s == value


def test_a_quoted_number_is_still_a_string(tmp_path):
    err = _error(tmp_path, second_start='"1.0e1"')
    assert err.field == "phases.second.t_start_s" and "expected a number" in err.message


RRR_URDF = CONFIG.parent / "urdf" / "rrr_arm.urdf"


@pytest.mark.parametrize("old, new, needles", [
    ('effort="100.0"', 'effort="0"', ["joint joint1", "effort", "0"]),
    ('effort="100.0"', 'effort="-5"', ["joint joint1", "effort", "-5"]),
    ('<mass value="1.5"/>', '<mass value="-1.5"/>', ["link link2", "mass", "-1.5"]),
    ('<mass value="1.5"/>', '<mass value="nan"/>', ["link link2", "mass", "nan"]),
    ('ixx="0.00045"', 'ixx="-0.00045"', ["link link3", "inertia", "semi-definite"]),
    ('ixx="0.00045"', 'ixx="nan"', ["link link3", "ixx", "nan"]),
    ('ixx="0.00045" ixy="0"', 'ixx="0.00045" ixy="0.5"', ["link link3", "semi-definite"]),
], ids=["effort 0", "effort -5", "mass -1.5", "mass nan", "ixx < 0", "ixx nan",
        "indefinite"])
def test_physically_impossible_urdf_values_are_refused_at_load(tmp_path, old, new, needles):
    """effort="0", a NaN or negative mass, a NaN or indefinite inertia were taken as they
    stand (a negative mass was refused, if at all, as "massless links"; a negative effort
    by Pinocchio, without naming the joint)."""
    text = RRR_URDF.read_text()
    assert old in text
    path = _description_with_urdf(tmp_path, text.replace(old, new, 1))
    with pytest.raises(ConfigError) as info:
        build_model(load_description(path))
    assert info.value.source.endswith("rrr_arm.urdf"), info.value
    for needle in needles:
        assert needle in str(info.value), info.value


def test_a_point_mass_link_loads(tmp_path):
    """A link with mass and no rotational inertia is a point mass: a body Pinocchio
    integrates (the rotor inertia keeps the mass matrix positive definite)."""
    text = RRR_URDF.read_text().replace(
        '<inertia ixx="0.00045" ixy="0" ixz="0" iyy="0.0104333" iyz="0" izz="0.0104333"/>',
        '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>', 1)
    assert build_model(load_description(_description_with_urdf(tmp_path, text))).nv == 6


@pytest.mark.parametrize("name", ["dualarm.yaml", "dualarm_ur5.yaml"])
def test_the_shipped_descriptions_load(name):
    """UR5's frame links (base, ee_link, tool0) have neither mass nor inertia: fine."""
    assert build_model(load_description(CONFIG / name)).nv in (6, 12)
