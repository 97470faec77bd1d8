"""A headless run exported to a bag keeps its plant fault and its joint-limit hits, so a
report from the bag says what the headless metrics say."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from dualarm_controller.gains import load_controller_config
from dualarm_controller.laws import make_law
from dualarm_msgs_util.bag import study_log_messages, write_messages
from dualarm_msgs_util.stamps import period_ns_of
from dualarm_sim.faults import schedule_messages
from dualarm_sim.model import build_model
from dualarm_sim.plant import MultiArmPlant
from dualarm_study.analysis.from_bag import report_from_bags
from dualarm_study.closed_loop import run_study
from dualarm_study.experiment import controller_metrics, load_setup

from ..conftest import CONFIG
from ..graph.scenarios import paper_first_phase


def test_a_bag_of_a_faulted_headless_run_reports_the_fault_and_the_limit_hits(tmp_path):
    setup = load_setup(paper_first_phase(tmp_path))
    config = load_controller_config(CONFIG / "controller.yaml", 2, 3, law="proposed")
    plant = MultiArmPlant(build_model(setup.description, plant=True))
    gravity = np.array(plant.model.gravity.linear)
    law = make_law("proposed", build_model(setup.description), config.gains, config.dt_s)

    def break_at_0_2_s(t_s: float) -> None:  # the plant fails from outside, mid-run
        if t_s >= 0.2:
            plant.model.gravity = pin.Motion(np.array([0.0, 0.0, np.nan]), np.zeros(3))

    log = run_study(plant, law, setup.timeline, config.rate_hz, progress=break_at_0_2_s)
    plant.model.gravity = pin.Motion(gravity, np.zeros(3))
    log = dataclasses.replace(log, joint_limit_hits={"position": {"arm1_joint2": 3},
                                                     "velocity": {"arm2_joint1": 1}})
    headless = controller_metrics(log, setup.timeline)
    assert headless["plant_fault"] is not None

    arms = build_model(setup.description)
    faults = schedule_messages(setup.timeline, arms.joint_names, setup.description.arm_names)
    bag = write_messages(tmp_path / "bag", study_log_messages(
        log, faults, period_ns_of(config.rate_hz), setup.timeline.duration_s))
    from_bag = report_from_bags([bag], tmp_path / "report", figures=False)["proposed"]
    assert from_bag["plant_fault"] == pytest.approx(headless["plant_fault"])
    assert from_bag["joint_limit_hits"]["position"]["arm1_joint2"] == 3
    assert from_bag["joint_limit_hits"]["velocity"]["arm2_joint1"] == 1
