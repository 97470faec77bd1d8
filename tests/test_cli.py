"""`dualarm` on bad input: status 2, one line naming the culprit, no traceback."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import CONFIG, REPO


def _dualarm(*args: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "dualarm_controller.cli", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def _one_line_error(result: subprocess.CompletedProcess, *needles: str) -> None:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = [ln for ln in result.stderr.splitlines() if ln.startswith("dualarm: error:")]
    assert len(lines) == 1, result.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_unknown_controller(tmp_path):
    _one_line_error(_dualarm("study", "--headless", "--controllers", "pid", "--out",
                             str(tmp_path)), "pid", "proposed")


def test_unknown_option():
    _one_line_error(_dualarm("study", "--headless", "--speed", "fast"), "--speed")


def test_missing_scenario_file(tmp_path):
    missing = tmp_path / "missing.yaml"
    _one_line_error(_dualarm("study", "--headless", "--scenario", str(missing)), str(missing))


def test_malformed_scenario_names_file_and_field(tmp_path):
    text = (CONFIG / "study_paper.yaml").read_text().replace("arm2_joint1: -1.0",
                                                             "arm2_joint9: -1.0")
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    _one_line_error(_dualarm("study", "--headless", "--scenario", str(path)),
                    str(path), "phases.p4_arm2_joint1_reversed.direction.arm2_joint9")


def test_malformed_urdf_is_one_line(tmp_path):
    (tmp_path / "urdf").mkdir()
    (tmp_path / "urdf" / "arm.urdf").write_text("<robot name='x'><link name='a'>")
    text = (CONFIG / "dualarm.yaml").read_text().replace("urdf/rrr_arm.urdf",
                                                         str(tmp_path / "urdf" / "arm.urdf"))
    desc = tmp_path / "dualarm.yaml"
    desc.write_text(text)
    result = _dualarm("study", "--headless", "--description", str(desc))
    _one_line_error(result, "arm.urdf", "malformed URDF")
    assert "urdfdom" not in result.stderr


@pytest.mark.parametrize("verb", [[], ["frobnicate"]])
def test_bad_verb(verb):
    _one_line_error(_dualarm(*verb))


def test_short_study_writes_metrics_and_report(tmp_path):
    text = (CONFIG / "study_paper.yaml").read_text()
    text = text[: text.index("      p3_arm1_joint1_reversed:")].replace("duration_s: 40.0",
                                                                        "duration_s: 12.0")
    scenario = tmp_path / "short.yaml"
    scenario.write_text(text)
    out = tmp_path / "out"
    result = _dualarm("study", "--headless", "--controllers", "proposed,ctc", "--scenario",
                      str(scenario), "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"proposed", "ctc", "meta"}
    phases = metrics["proposed"]["phases"]
    assert [p["name"] for p in phases][:2] == ["p1_nominal", "p2_external_force"]
    assert (out / "report.md").read_text().count("| proposed |") == len(phases)
    assert str(out / "report.md") in result.stdout


@pytest.mark.parametrize("args, needle", [
    (["--direction", "arm1_joint1"], "--direction 'arm1_joint1'"),
    (["--wrench", "arm2=0,0"], "--wrench arm2"),
    (["--mass-scale", "arm2=big"], "values must be numbers"),
    ([], "give at least one of"),
])
def test_fault_arguments_are_checked_before_any_traffic(args, needle):
    _one_line_error(_dualarm("fault", *args), needle)
