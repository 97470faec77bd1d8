"""Metrics from a bag equal metrics from the arrays; `dualarm report` writes real outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import rosbags_message, typestore
from dualarm_msgs_util.bag_writer import write_messages
from dualarm_sim.fault_messages import schedule_message, schedule_messages
from dualarm_study.analysis.bag_export import study_log_messages, write_study_log_bag
from dualarm_study.analysis.from_bag import load_run
from dualarm_study.analysis.metrics import run_metrics
from dualarm_study.cli import main as dualarm
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.spec import load_spec

LAWS = ("proposed", "ctc")
MIN_COLOURS = 16


@pytest.fixture(scope="session")
def study_bags(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """Per law: the headless run, its spec and the bag written from it."""
    spec = load_spec()
    out = {}
    root = tmp_path_factory.mktemp("study_bags")
    for law in LAWS:
        run = HeadlessRunner().run(spec, law)
        path = write_study_log_bag(root / law, run, spec)
        out[law] = (run, spec, path)
    return out


@pytest.mark.parametrize("law", LAWS)
def test_metrics_from_bag_equal_metrics_from_arrays(study_bags: dict, law: str) -> None:
    direct, spec, path = study_bags[law]
    run = load_run(path)
    assert run.name == law
    assert run.phases == list(spec.phases)
    np.testing.assert_array_equal(run.samples.t_s, direct.t_s)
    np.testing.assert_array_equal(run.samples.e_rad, direct.e_rad)
    np.testing.assert_array_equal(run.samples.torque_nm, direct.torque_nm)
    # One representation both ways: the bag gives back what the headless run holds.
    np.testing.assert_array_equal(run.samples.dq_rad_s, direct.dq_rad_s)
    np.testing.assert_array_equal(run.samples.direction_gain, direct.direction_gain)
    assert set(run.samples.internals) == set(direct.internals)
    from_bag = run_metrics(run.samples, run.phases)
    from_arrays = run_metrics(direct, spec.phases)
    # true_accel - nominal in the bag vs the logged difference: equal to rounding
    for pb, pa in zip(from_bag["phases"], from_arrays["phases"], strict=True):
        eso_b, eso_a = pb.pop("eso_rms_error"), pa.pop("eso_rms_error")
        assert pb == pa
        assert (eso_b is None) == (eso_a is None)
        if eso_a is not None:
            np.testing.assert_allclose(eso_b, eso_a, rtol=1e-9, atol=1e-12)
    assert from_bag["diverged_at_s"] == from_arrays["diverged_at_s"]
    assert run.divergence_reason == run.samples.divergence_reason == direct.divergence_reason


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
        direct, spec, _ = study_bags[law]
        assert [p["name"] for p in metrics[law]["phases"]] == [
            p.name for p in spec.timeline.phases]
        assert metrics[law]["phases"][0]["rms_error_deg"] == run_metrics(
            direct, spec.phases)["phases"][0]["rms_error_deg"]
    report = (out / "report.md").read_text()
    assert all(f"| {law} |" in report for law in LAWS)
    figures = sorted(out.glob("*.png"))
    assert {"fig_tracking_errors.png", "fig_torques.png", "fig_sync_errors.png"} <= {
        f.name for f in figures}
    assert all(_pixels_vary(f) for f in figures)


def test_the_phases_come_from_the_one_message_schedule_alone(study_bags: dict, tmp_path):
    """A recorder that joined after more than 100 fault messages finds no schedule message
    on /scenario/faults: the phases come from /scenario/schedule."""
    run, spec, _ = study_bags["proposed"]
    whole = schedule_message(schedule_messages(spec.timeline, spec.model.joint_names,
                                               spec.description.arm_names))
    data = bytes(typestore().serialize_cdr(rosbags_message(whole, tp.SCHEDULE.ros_type),
                                           tp.SCHEDULE.ros_type))
    messages = [(tp.SCHEDULE, 0, data), *study_log_messages(run, spec, fault_messages=[])]
    bag = write_messages(tmp_path / "bag", messages)
    assert load_run(bag).phases == list(spec.phases)
