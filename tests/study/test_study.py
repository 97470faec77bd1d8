"""The headless study: the paper's claims, divergence handling, the metrics contract."""

from __future__ import annotations

import dataclasses
import json
import warnings

import numpy as np
import pytest

from dualarm_sim.scenario import scenario_tree, timeline_from_parameters
from dualarm_study.analysis.metrics import worst
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.runner import law_metrics, run_laws, write_outputs
from dualarm_study.spec import StudySpec, load_spec

from ..conftest import CONFIG

PHASE_FIELDS = {"name", "t_start", "t_end", "rms_error_deg", "max_abs_error_deg",
                "rms_sync_error_deg", "peak_torque_nm", "recovery_s", "chattering_nm",
                "nussbaum_gain_end"}


def _setup_until(t_end_s: float, scenario: str = "study_paper.yaml"):
    """The shipped scenario cut to its phases that start before t_end_s."""
    params = scenario_tree(CONFIG / scenario)
    params["duration_s"] = t_end_s
    params["phases"] = {k: v for k, v in params["phases"].items() if v["t_start_s"] < t_end_s}
    spec = load_spec(CONFIG / scenario, controller=CONFIG / "controller.yaml")
    timeline = timeline_from_parameters(params, str(CONFIG / scenario), spec.model.joint_names,
                                        spec.description.arm_names)
    return spec.with_timeline(timeline, params)


def _metrics(law: str, spec: StudySpec) -> dict:
    return law_metrics(HeadlessRunner().run(spec, law), spec)


@pytest.fixture(scope="module")
def first_two_phases():
    setup = _setup_until(20.0)
    return {law: _metrics(law, setup) for law in ("proposed", "ssmc")}


def test_eso_keeps_both_arms_on_track_under_the_external_force(first_two_phases):
    """Paper claim: with the ESO, the 10 N push on arm 2 leaves errors small in both arms,
    while SSMC degrades in both (arm 1 through the cross-coupling)."""
    prop = first_two_phases["proposed"]["phases"][1]
    ssmc = first_two_phases["ssmc"]["phases"][1]
    assert prop["name"] == "p2_external_force"
    for arm in range(2):
        p, s = max(prop["rms_error_deg"][arm]), max(ssmc["rms_error_deg"][arm])
        assert p < 0.2 * s, f"arm {arm + 1}: proposed {p:.2f} deg vs ssmc {s:.2f} deg"
    assert worst(prop["rms_sync_error_deg"]) < 0.2 * worst(ssmc["rms_sync_error_deg"])
    assert worst(prop["max_abs_error_deg"]) < 5.0


def test_nominal_phase_tracks_within_a_degree(first_two_phases):
    p1 = first_two_phases["proposed"]["phases"][0]
    assert worst(p1["rms_error_deg"]) < 0.5
    assert first_two_phases["proposed"]["diverged_at_s"] is None


def test_the_paper_study_stays_inside_the_urdf_limits(first_two_phases):
    """The limits must not shape the paper's results: no joint reaches one."""
    for law, metrics in first_two_phases.items():
        hits = metrics["joint_limit_hits"]
        assert set(hits) == {"position", "velocity"}
        assert not any(n for kind in hits.values() for n in kind.values()), (law, hits)
        assert metrics["plant_fault"] is None


def test_a_diverging_run_is_reported_not_raised():
    """CTC has no direction adaptation: a reversed actuator loses the arm. The run must stop
    cleanly, list every phase, and keep metrics up to the divergence time."""
    spec = load_spec(CONFIG / "study_paper.yaml", controller=CONFIG / "controller.yaml")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning flood
        metrics = _metrics("ctc", spec)
    t_div = metrics["diverged_at_s"]
    assert t_div is not None and 20.0 < t_div < 30.0
    assert metrics["divergence_reason"]
    phases = metrics["phases"]
    assert [p["name"] for p in phases] == [p.name for p in spec.timeline.phases]
    assert phases[0]["reached"] and phases[2]["reached"] and not phases[3]["reached"]
    assert phases[3]["rms_error_deg"] is None
    assert np.isfinite(worst(phases[2]["max_abs_error_deg"]))
    json.dumps(metrics, allow_nan=False)  # no NaN in the table


def test_metrics_json_contract(tmp_path):
    setup_path = tmp_path / "short.yaml"
    text = (CONFIG / "study_paper.yaml").read_text()
    setup_path.write_text(text[: text.index("      p2_external_force:")].replace(
        "duration_s: 40.0", "duration_s: 3.0").replace("t_end_s: 10.0", "t_end_s: 3.0"))
    metrics = run_laws(load_spec(setup_path), ["proposed", "ssmc"], HeadlessRunner(),
                       tmp_path / "out")
    on_disk = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert on_disk == json.loads(json.dumps(metrics))
    assert {"versions", "parameters", "seed", "wall_time_s"} <= set(on_disk["meta"])
    for law in ("proposed", "ssmc"):
        (phase,) = on_disk[law]["phases"]
        assert PHASE_FIELDS <= set(phase)
        for key in ("rms_error_deg", "max_abs_error_deg", "peak_torque_nm", "nussbaum_gain_end"):
            assert np.shape(phase[key]) == (2, 3), key
        assert np.shape(phase["rms_sync_error_deg"]) == (3,)
        assert phase["recovery_s"] is None  # no direction fault in this phase
        assert on_disk[law]["plant_fault"] is None
        assert set(on_disk[law]["joint_limit_hits"]["position"]) == set(
            on_disk["meta"]["joint_names"])


def test_a_non_finite_metric_is_written_as_null_and_the_others_are_kept(tmp_path):
    """A plant that blows up (a torque of inf) ended the study with "Out of range float
    values are not JSON compliant: inf" and no metrics.json at all."""
    spec = _setup_until(0.5)
    run = HeadlessRunner().run(spec, "proposed")
    torque = run.torque_nm.copy()
    torque[10, 2] = np.inf
    metrics = {"proposed": law_metrics(dataclasses.replace(run, torque_nm=torque), spec),
               "meta": {"scenario": "blow-up", "rate": np.nan}}
    write_outputs(metrics, tmp_path)
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    (phase,) = on_disk["proposed"]["phases"]
    assert phase["peak_torque_nm"][0] == [metrics["proposed"]["phases"][0]["peak_torque_nm"][0][0],
                                          metrics["proposed"]["phases"][0]["peak_torque_nm"][0][1],
                                          None]
    assert phase["chattering_nm"] is None  # the inf reaches the mean torque step too
    assert phase["rms_error_deg"] == metrics["proposed"]["phases"][0]["rms_error_deg"]
    assert on_disk["meta"] == {"scenario": "blow-up", "rate": None}
    assert (tmp_path / "report.md").is_file()


def test_two_ur5_arms_stay_bounded():
    """Nothing is tied to the paper's arm: 10 s of the proposed law on two UR5 arms."""
    spec = load_spec(CONFIG / "study_ur5.yaml", CONFIG / "dualarm_ur5.yaml",
                     CONFIG / "controller_ur5.yaml")
    run = HeadlessRunner().run(spec, "proposed")
    assert run.diverged_at_s is None
    assert run.q_rad.shape == (1000, 12)
    assert np.max(np.abs(np.rad2deg(run.e_rad))) < 5.0
    assert np.max(np.abs(run.torque_nm)) < 150.0
