"""Metrics from a bag equal metrics from the arrays; `dualarm report` writes real outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dualarm_controller.gains import load_controller_config
from dualarm_msgs_util.bag import write_study_log_bag
from dualarm_msgs_util.stamps import period_ns_of
from dualarm_sim.faults import schedule_messages
from dualarm_sim.model import build_model
from dualarm_study.analysis.from_bag import load_run
from dualarm_study.analysis.metrics import run_metrics
from dualarm_study.cli import main as dualarm
from dualarm_study.experiment import (
    controller_metrics,
    load_setup,
    log_samples,
    phase_spans,
    run_controller,
)

LAWS = ("proposed", "ctc")
MIN_COLOURS = 16


@pytest.fixture(scope="session")
def study_bags(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Per law: the headless StudyLog, its timeline and the bag written from it."""
    setup = load_setup()
    arms = build_model(setup.description)
    faults = schedule_messages(setup.timeline, arms.joint_names, setup.description.arm_names)
    out = {}
    root = tmp_path_factory.mktemp("study_bags")
    for law in LAWS:
        config = load_controller_config(None, arms.n_arms, arms.n_joints, law=law)
        log = run_controller(setup, law, config)
        path = write_study_log_bag(root / law, log, faults, period_ns_of(config.rate_hz),
                                   setup.timeline.duration_s, gain_set=config.gain_set)
        out[law] = (log, setup.timeline, path)
    return out


@pytest.mark.parametrize("law", LAWS)
def test_metrics_from_bag_equal_metrics_from_arrays(study_bags: dict, law: str) -> None:
    log, timeline, path = study_bags[law]
    run = load_run(path)
    assert run.name == law
    assert run.phases == phase_spans(timeline)
    direct = log_samples(log)
    np.testing.assert_array_equal(run.samples.t_s, direct.t_s)
    np.testing.assert_array_equal(run.samples.e_rad, direct.e_rad)
    np.testing.assert_array_equal(run.samples.torque_nm, direct.torque_nm)
    from_bag = run_metrics(run.samples, run.phases)
    from_arrays = run_metrics(direct, phase_spans(timeline))
    # true_accel - nominal in the bag vs the logged difference: equal to rounding
    for pb, pa in zip(from_bag["phases"], from_arrays["phases"], strict=True):
        eso_b, eso_a = pb.pop("eso_rms_error"), pa.pop("eso_rms_error")
        assert pb == pa
        assert (eso_b is None) == (eso_a is None)
        if eso_a is not None:
            np.testing.assert_allclose(eso_b, eso_a, rtol=1e-9, atol=1e-12)
    assert from_bag["diverged_at_s"] == from_arrays["diverged_at_s"]
    assert run.divergence_reason == controller_metrics(log, timeline)["divergence_reason"]


def _pixels_vary(path: Path) -> bool:
    import matplotlib.image as mpimg

    img = mpimg.imread(path)
    colours = np.unique(img.reshape(-1, img.shape[-1]), axis=0)
    return len(colours) >= MIN_COLOURS and float(img.std()) > 0


def test_report_from_bags_writes_metrics_report_and_figures(study_bags: dict,
                                                             tmp_path: Path) -> None:
    out = tmp_path / "report"
    bags = [str(study_bags[law][2]) for law in LAWS]
    assert dualarm(["report", *bags, "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {*LAWS, "meta"}
    for law in LAWS:
        log, timeline, _ = study_bags[law]
        assert [p["name"] for p in metrics[law]["phases"]] == [p.name for p in timeline.phases]
        assert metrics[law]["phases"][0]["rms_error_deg"] == run_metrics(
            log_samples(log), phase_spans(timeline))["phases"][0]["rms_error_deg"]
    report = (out / "report.md").read_text()
    assert all(f"| {law} |" in report for law in LAWS)
    figures = sorted(out.glob("*.png"))
    assert {"fig_tracking_errors.png", "fig_torques.png", "fig_sync_errors.png"} <= {
        f.name for f in figures}
    assert all(_pixels_vary(f) for f in figures)
