"""A plant fault ends a graph study where it ends the headless study: the same samples, the
same `plant_fault`, no divergence blamed on the law (real nodes on a private DDS domain,
real Pinocchio plants broken from outside at a chosen time)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dualarm_msgs_util import topics
from dualarm_sim import simulator_node
from dualarm_sim.plant import MultiArmPlant
from dualarm_study import experiment
from dualarm_study.analysis.assemble import RunAssembler
from dualarm_study.analysis.metrics import run_metrics
from dualarm_study.graph_study import run_in_process
from dualarm_study.runner import law_metrics
from dualarm_study.spec import load_spec

from .same_metrics import assert_same_metrics
from .scenarios import short_scenario

DURATION_S = 2.0
#: The plant's gravity turns NaN in the step that starts here (sim s), mid-phase.
BREAK_AT_S = 1.0
RATE_HZ = 100.0
JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]


class BreakingPlant(MultiArmPlant):
    """The real plant, whose model is broken (NaN gravity) from BREAK_AT_S on: its steps
    then fail to integrate and it keeps its last finite state, as after any plant fault."""

    def step(self, torque_cmd_nm: np.ndarray, duration_s: float) -> str | None:
        if self.t_s >= BREAK_AT_S - 1e-9:
            self.model.gravity = pin.Motion(np.array([0.0, 0.0, np.nan]), np.zeros(3))
        return super().step(torque_cmd_nm, duration_s)


def test_a_graph_study_stops_at_a_plant_fault_like_the_headless_study(tmp_path, domain_id,
                                                                      monkeypatch):
    """The graph study used to sample the kept (frozen) state until the scenario's end, so
    its metrics after the fault differed from the headless run's."""
    monkeypatch.setattr(experiment, "MultiArmPlant", BreakingPlant)
    monkeypatch.setattr(simulator_node, "MultiArmPlant", BreakingPlant)
    scenario = short_scenario(tmp_path, duration_s=DURATION_S)
    spec = load_spec(scenario)
    log = experiment.HeadlessRunner().run(spec, "proposed")
    headless = law_metrics(log, spec)
    assert headless["plant_fault"] is not None and "non-finite" in headless["plant_fault"][
        "reason"]
    assert headless["plant_fault"]["t_s"] == pytest.approx(BREAK_AT_S + 1 / RATE_HZ)

    collector = run_in_process(spec, "proposed", domain_id)
    assembler = collector.assembler
    graph = assembler.samples()
    assert len(graph.t_s) == len(log.t_s) == int(round(BREAK_AT_S * RATE_HZ)) + 1
    np.testing.assert_allclose(graph.q_rad, log.q_rad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(graph.torque_nm, log.torque_nm, rtol=0, atol=1e-9)
    metrics = run_metrics(graph, assembler.phases(DURATION_S))
    metrics["divergence_reason"] = assembler.divergence_reason
    expected = {k: headless[k] for k in metrics}
    assert_same_metrics(metrics, expected)
    assert metrics["plant_fault"] == headless["plant_fault"]
    assert metrics["diverged_at_s"] is None and metrics["divergence_reason"] is None


def _run_with(*events: str) -> RunAssembler:
    run = RunAssembler(JOINTS, 2)
    for text in events:
        run.add_event(text)
    return run


def test_whichever_of_divergence_and_plant_fault_comes_first_ends_the_run():
    """As in the headless study: a plant fault at t ends the step before t, so the law is
    never judged on the kept state at t or later; a divergence before it ends the run
    before the plant ever faults. Limit hits after the end are not the run's."""
    fault = topics.study_event_json("plant_fault", 1.01, reason="the state became non-finite")
    late = topics.study_event_json("diverged", 1.01, reason="joint speed exceeds 100 rad/s")
    early = topics.study_event_json("diverged", 0.5, reason="non-finite joint state")
    hit = topics.study_event_json("joint_limit", 1.5, joint="arm1_joint1", kind="position",
                                  count=3)

    after = _run_with(late, hit, fault)  # the collector's test ran before the event came
    assert after.plant_fault == {"t_s": 1.01, "reason": "the state became non-finite"}
    assert after.diverged_at_s is None and after.divergence_reason is None
    assert after.stopped_at_s == 1.01
    assert after.joint_limit_hits["position"]["arm1_joint1"] == 0

    before = _run_with(fault, early)
    assert before.plant_fault is None
    assert before.diverged_at_s == 0.5 and before.divergence_reason == "non-finite joint state"
    assert before.stopped_at_s == 0.5
