"""`dualarm sweep`: outputs, bad input, the same results with any number of jobs and on a
Dask cluster (a real LocalCluster on 127.0.0.1), and `--case K` rerun by `dualarm study`
headless and over the node graph."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dualarm_study.experiment import HeadlessRunner
from dualarm_study.graph_study import run_in_process
from dualarm_study.spec import load_spec
from dualarm_study.sweep.cases import (
    case_timeline,
    draw_cases,
    write_case_scenario,
)
from dualarm_study.sweep.config import SweepConfig, load_sweep_config
from dualarm_study.sweep.engines import run_sweep
from dualarm_study.sweep.outputs import FIGURES
from dualarm_study.sweep.scoring import SUMMARY_KEYS, evaluate, run_timeline

from ..conftest import CONFIG, assert_one_line_error, dualarm

#: Short cases (4 s instead of 12 s) keep these tests to seconds: the scoring is the same.
SHORT = {"duration_s: 12.0": "duration_s: 4.0",
         "first_fault_s: [3.0, 5.0]": "first_fault_s: [1.2, 1.6]",
         "second_fault_after_s: [2.5, 4.0]": "second_fault_after_s: [1.0, 1.4]",
         "onset_s: [0.5, 2.5]": "onset_s: [0.2, 1.0]"}


def _sweep_file(tmp_path: Path, edits: dict[str, str] | None = None,
                name: str = "sweep.yaml") -> Path:
    text = (CONFIG / "sweep.yaml").read_text()
    for old, new in {**SHORT, **(edits or {})}.items():
        assert old in text, old
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


def _comparable(results: list[dict]) -> list[dict]:
    """Results without their wall times (the only thing allowed to differ)."""
    return [{k: v for k, v in r.items() if k != "wall_time_s"} for r in results]


@pytest.fixture(scope="module")
def short_config(tmp_path_factory) -> SweepConfig:
    return load_sweep_config(_sweep_file(tmp_path_factory.mktemp("sweep")))


def test_the_shipped_ranges_are_the_issue_s(tmp_path):
    """1-3 joints; gains -1, -0.3, +0.3; restored, swapped, cumulative and none; forces
    up to 30 N; masses +-50 %; 12 s cases."""
    c = load_sweep_config()
    assert set(c.joint_count_choices) == {1, 2, 3}
    assert set(c.fault_gain_choices) == {-1.0, -0.3, 0.3}
    assert set(c.kind_choices) == {"restore", "swap", "cumulative", "none"}
    assert c.force_magnitude_n[1] == 30.0 and c.mass_scale == (0.5, 1.5)
    assert c.duration_s == 12.0
    cases = draw_cases(200, 7, c)
    assert {case.kind for case in cases} == set(c.kind_choices)
    for case in cases:
        for gains in (case.first_direction_gains, case.second_direction_gains):
            assert set(gains.values()) <= {-1.0, -0.3, 0.3}
        assert len(case.first_direction_gains) <= 3, "one event hits 1 to 3 joints"
        if case.kind == "cumulative":
            assert case.first_direction_gains.keys() <= case.second_direction_gains.keys()
        else:
            assert len(case.second_direction_gains) <= 3
        assert case.force_magnitude_n <= 30.0 + 1e-9 and case.mass_error <= 0.5
        assert 0.0 < case.first_fault_s < case.second_fault_s < c.duration_s
    assert draw_cases(200, 7, c) == cases, "a seed draws the same cases"
    assert draw_cases(20, 8, c) != cases[:20]


def test_same_results_with_one_or_two_jobs(short_config):
    cases = draw_cases(4, 3, short_config)
    one = run_sweep(cases, ["proposed"], short_config, jobs=1)
    two = run_sweep(cases, ["proposed"], short_config, jobs=2)
    assert [r["case"].index for r in two["proposed"]["results"]] == [0, 1, 2, 3]
    assert _comparable(one["proposed"]["results"]) == _comparable(two["proposed"]["results"])


def test_cluster_run_equals_the_local_run(short_config):
    """A Dask LocalCluster on loopback, two worker processes: the same results."""
    distributed = pytest.importorskip("distributed")
    cases = draw_cases(3, 5, short_config)
    local = run_sweep(cases, ["ssmc"], short_config, jobs=1)
    with distributed.LocalCluster(host="127.0.0.1", n_workers=2, threads_per_worker=1,
                                  processes=True, dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        seen: list[int] = []
        remote = run_sweep(cases, ["ssmc"], short_config,
                                 cluster=cluster.scheduler_address,
                                 progress=lambda law, done, total: seen.append(done))
    assert seen == [1, 2, 3]
    assert _comparable(remote["ssmc"]["results"]) == _comparable(local["ssmc"]["results"])


def test_sweep_writes_json_csv_report_and_figures(tmp_path):
    config = _sweep_file(tmp_path)
    out = tmp_path / "out"
    result = dualarm("sweep", "--cases", "3", "--seed", "4", "--laws", "proposed,ssmc",
                      "--jobs", "2", "--config", str(config), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert "proposed: 3/3 cases" in result.stderr and "ssmc: 3/3 cases" in result.stderr
    data = json.loads((out / "sweep.json").read_text())
    assert set(data) == {"proposed", "ssmc", "meta"}
    for law in ("proposed", "ssmc"):
        assert tuple(data[law]) == SUMMARY_KEYS
        assert data[law]["cases"] == 3 and data[law]["wall_time_s"] > 0.0
    assert data["meta"]["seed"] == 4 and data["meta"]["config"] == str(config)
    with (out / "cases.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert sorted((r["law"], int(r["case"])) for r in rows) == [
        (law, k) for law in ("proposed", "ssmc") for k in range(3)]
    for law in ("proposed", "ssmc"):
        passed = sum(r["passed"] == "True" for r in rows if r["law"] == law)
        assert passed == data[law]["passed"]
        peaks = [float(r[f"peak{n}_deg"]) for r in rows if r["law"] == law for n in (1, 2)]
        assert math.isclose(max(peaks), data[law]["worst_peak_deg"])
    report = (out / "report.md").read_text()
    assert "| proposed | 3 |" in report and "| ssmc | 3 |" in report
    for name in FIGURES:
        assert (out / name).read_bytes()[:4] == b"\x89PNG", name
    assert str(out / "sweep.json") in result.stdout


def test_case_file_is_rerun_by_dualarm_study_headless(tmp_path, short_config):
    config = _sweep_file(tmp_path)
    scenario = tmp_path / "case2.yaml"
    result = dualarm("sweep", "--seed", "9", "--cases", "5", "--case", "2", "--config",
                      str(config), "--out", str(scenario))
    assert result.returncode == 0, result.stderr
    case = draw_cases(5, 9, short_config)[2]
    assert f"kind {case.kind}" in scenario.read_text()
    expected = evaluate(case, "proposed", config=short_config)
    out = tmp_path / "study"
    result = dualarm("study", "--headless", "--controllers", "proposed", "--scenario",
                      str(scenario), "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    phases = json.loads((out / "metrics.json").read_text())["proposed"]["phases"]
    for event, name in zip(expected["events"], ("fault1", "fault2"), strict=True):
        phase = next(p for p in phases if p["name"].endswith(name))
        assert phase["t_start"] == pytest.approx(
            case.first_fault_s if name == "fault1" else case.second_fault_s)
        peak = max(max(arm) for arm in phase["max_abs_error_deg"])
        assert peak == pytest.approx(event["peak_deg"], rel=1e-9)


def test_case_file_is_rerun_over_the_graph(tmp_path, short_config, domain_id):
    """The lockstep graph (simulator, controller, scenario nodes over DDS) runs the case
    file and reproduces the sweep's own headless run."""
    case = draw_cases(2, 6, short_config)[1]
    scenario = write_case_scenario(case, short_config, tmp_path / "case.yaml")
    spec = load_spec(scenario)
    collector = run_in_process(spec, "proposed", domain_id)
    graph = collector.assembler.samples()
    log = run_timeline(case_timeline(case, short_config), short_config,
                             "proposed", "robust")
    assert len(graph.t_s) == len(log.t_s) == 400
    np.testing.assert_allclose(graph.q_rad, log.q_rad, rtol=0, atol=1e-12)
    # and the headless study of the same file is the same run
    study = HeadlessRunner().run(spec, "proposed")
    np.testing.assert_array_equal(study.q_rad, log.q_rad)


@pytest.mark.parametrize(("args", "needles"), [
    (["--laws", "proposed,pid"], ["--laws", "pid", "proposed"]),
    (["--laws", ","], ["--laws"]),
    (["--cases", "0"], ["--cases", "0"]),
    (["--jobs", "0"], ["--jobs"]),
    (["--seed", "-1"], ["--seed"]),
    (["--cases", "many"], ["--cases", "many"]),
    (["--case", "5", "--cases", "5"], ["--case 5", "out of range", "0 to 4"]),
    (["--case", "-1"], ["--case -1", "out of range"]),
    (["--config", "/nonexistent/sweep.yaml"], ["/nonexistent/sweep.yaml", "not found"]),
])
def test_bad_arguments_are_one_line(tmp_path, args, needles):
    assert_one_line_error(dualarm("sweep", "--out", str(tmp_path / "out"), *args), *needles)
    assert not (tmp_path / "out" / "sweep.json").exists()


@pytest.mark.parametrize(("edit", "needles"), [
    ({"scale: [0.5, 1.5]": "scale: [1.5, 0.5]"}, ["mass.scale", "low <= high"]),
    ({"scale: [0.5, 1.5]": "scale: [0.0, 1.5]"}, ["mass.scale[0]", "must be >="]),
    ({"magnitude_n: [5.0, 30.0]": "magnitude_n: [5.0, 3000.0]"}, ["force.magnitude_n"]),
    ({"probability: 0.5                           # share of cases with a mass error":
      "probability: 1.5"}, ["mass.probability", "<= 1"]),
    ({"fault_gain_choices: [-1.0, -1.0, -0.3, 0.3]": "fault_gain_choices: [-1.0, 0.0]"},
     ["fault_gain_choices[1]", "zero"]),
    ({"fault_gain_choices: [-1.0, -1.0, -0.3, 0.3]": "fault_gain_choices: [-2.0]"},
     ["fault_gain_choices[0]"]),
    ({"joint_count_choices: [1, 1, 1, 2, 3]": "joint_count_choices: [1, 2.5]"},
     ["joint_count_choices[1]", "whole"]),
    ({"kind_choices: [restore, swap, cumulative, none]": "kind_choices: [restore, flip]"},
     ["kind_choices[1]", "flip"]),
    ({"second_fault_after_s: [1.0, 1.4]": "second_fault_after_s: [1.0, 3.0]"},
     ["second_fault_after_s", "duration_s"]),
    ({"onset_s: [0.2, 1.0]": "onset_s: [0.2, 2.0]"}, ["force.onset_s", "before the first"]),
    # The sweep's files are its own to name (they fell back to the study's defaults).
    ({"    description_file: config/dualarm.yaml\n": ""}, ["description_file", "missing"]),
    ({"    controller_file: config/controller.yaml\n": ""}, ["controller_file", "missing"]),
])
def test_bad_config_names_file_and_field(tmp_path, edit, needles):
    config = _sweep_file(tmp_path, edit, name="bad_sweep.yaml")
    assert_one_line_error(dualarm("sweep", "--config", str(config), "--out", str(tmp_path / "o")),
                    "bad_sweep.yaml", *needles)
