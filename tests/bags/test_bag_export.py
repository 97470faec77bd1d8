"""A headless run exported to a bag keeps its plant fault and its joint-limit hits, so a
report from the bag says what the headless metrics say."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from dualarm_controller.laws import make_law
from dualarm_msgs_util.bag_writer import write_messages
from dualarm_sim.plant import MultiArmPlant
from dualarm_study.analysis.bag_export import study_log_messages
from dualarm_study.analysis.from_bag import report_from_bags
from dualarm_study.closed_loop import run_study
from dualarm_study.runner import law_metrics
from dualarm_study.spec import load_spec

from ..conftest import CONFIG
from ..graph.scenarios import paper_first_phase


def test_a_bag_of_a_faulted_headless_run_reports_the_fault_and_the_limit_hits(tmp_path):
    spec = load_spec(paper_first_phase(tmp_path), controller=CONFIG / "controller.yaml")
    config = spec.law_config("proposed")
    plant = MultiArmPlant(spec.plant_model())
    gravity = np.array(plant.model.gravity.linear)
    law = make_law("proposed", spec.model, config.gains, config.dt_s)

    def break_at_0_2_s(t_s: float) -> None:  # the plant fails from outside, mid-run
        if t_s >= 0.2:
            plant.model.gravity = pin.Motion(np.array([0.0, 0.0, np.nan]), np.zeros(3))

    log = run_study(plant, law, spec.timeline, config.rate_hz, progress=break_at_0_2_s)
    plant.model.gravity = pin.Motion(gravity, np.zeros(3))
    log = dataclasses.replace(log, joint_limit_hits={"position": {"arm1_joint2": 3},
                                                     "velocity": {"arm2_joint1": 1}})
    headless = law_metrics(log, spec)
    assert headless["plant_fault"] is not None

    bag = write_messages(tmp_path / "bag", study_log_messages(log, spec))
    from_bag = report_from_bags([bag], tmp_path / "report", figures=False)["proposed"]
    assert from_bag["plant_fault"] == pytest.approx(headless["plant_fault"])
    assert from_bag["joint_limit_hits"]["position"]["arm1_joint2"] == 3
    assert from_bag["joint_limit_hits"]["velocity"]["arm2_joint1"] == 1
