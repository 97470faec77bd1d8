"""The study over the real node graph (real DDS on 127.0.0.1, private domain per test)."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from dualarm_study.analysis.metrics import run_metrics
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.graph_study import run_in_process, run_multi_process
from dualarm_study.spec import load_spec

from ..sim.sensor_descriptions import NOISY, sensor_description
from .same_metrics import assert_same_metrics
from .scenarios import no_reversal_scenario, short_scenario


def _headless(law: str, scenario):
    spec = load_spec(scenario)
    return HeadlessRunner().run(spec, law), list(spec.phases)


@pytest.mark.parametrize("law", ["proposed", "ssmc"])
def test_lockstep_in_process_reproduces_the_headless_run(tmp_path, domain_id, law):
    scenario = short_scenario(tmp_path)
    collector = run_in_process(load_spec(scenario), law, domain_id)
    graph = collector.assembler.samples()
    headless, spans = _headless(law, scenario)
    assert len(graph.t_s) == len(headless.t_s) == 600
    np.testing.assert_allclose(graph.q_rad, headless.q_rad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(graph.torque_nm, headless.torque_nm, rtol=0, atol=1e-9)
    phases = collector.assembler.phases(6.0)
    assert [(p.name, p.t_start_s, p.direction_change) for p in phases] == [
        (p.name, p.t_start_s, p.direction_change) for p in spans]
    assert_same_metrics(run_metrics(graph, phases), run_metrics(headless, spans))


def test_each_node_in_its_own_process(tmp_path, domain_id):
    """simulator, controller and scenario started through their entry points."""
    scenario = short_scenario(tmp_path, duration_s=3.0)
    logs = tmp_path / "logs"
    logs.mkdir()
    collector = run_multi_process(load_spec(scenario), "proposed", domain_id, log_dir=logs)
    graph = collector.assembler.samples()
    headless, spans = _headless("proposed", scenario)
    assert_same_metrics(run_metrics(graph, collector.assembler.phases(3.0)),
                         run_metrics(headless, spans))
    assert "lockstep" in (logs / "simulator.log").read_text()
    json.dumps(run_metrics(graph, spans), allow_nan=False)


def test_back_to_back_runs_in_one_process_all_complete(tmp_path, domain_id):
    """`dualarm study --controllers a,b` runs one graph after another in one process on
    one domain: the first run's observers must not linger into the next."""
    scenario = short_scenario(tmp_path, duration_s=2.0)
    for k in range(3):
        collector = run_multi_process(load_spec(scenario), "ssmc", domain_id,
                                      bag_dir=tmp_path / f"bag{k}")
        assert collector.complete == 200, collector.received()


def test_a_collector_that_falls_behind_loses_nothing(tmp_path, domain_id, monkeypatch):
    """The 39.99 s stall: an observer busy for a while (here 1 s, about 600 periods of
    the lockstep loop) used to lose samples to keep-last-100 history, and the run then
    waited for parts that never came. Now every sample arrives and the run completes."""
    from dualarm_study import graph_study
    from dualarm_study.graph_collector import StudyCollector

    take = graph_study.take_all
    collectors: list = []
    paused: list[int] = []
    real_init = StudyCollector.__init__

    def remember(self, *args, **kwargs):
        real_init(self, *args, **kwargs)
        collectors.append(self)

    def slow_take(nodes):
        if not paused and collectors and collectors[0].complete >= 50:
            paused.append(collectors[0].complete)
            time.sleep(1.0)
        return take(nodes)

    monkeypatch.setattr(StudyCollector, "__init__", remember)
    monkeypatch.setattr(graph_study, "take_all", slow_take)
    scenario = short_scenario(tmp_path, duration_s=6.0)
    collector = run_multi_process(load_spec(scenario), "ssmc", domain_id,
                                  bag_dir=tmp_path / "bag")
    assert paused
    assert collector.complete == 600, collector.received()


def test_lockstep_with_noisy_delayed_sensors_reproduces_the_headless_run(tmp_path, domain_id):
    """The issue's sensor block plus noise (17 bit, difference velocity, a period of
    delay each way): the same seed gives the same run over the graph and headless."""
    scenario = no_reversal_scenario(tmp_path, duration_s=2.0)
    description = sensor_description(tmp_path, NOISY)
    spec = load_spec(scenario, description)
    collector = run_in_process(spec, "ctc", domain_id)
    graph = collector.assembler.samples()
    headless = HeadlessRunner().run(spec, "ctc")
    assert len(graph.t_s) == len(headless.t_s) == 200
    # Bit for bit: the same readings, hence the same commands and the same true motion.
    np.testing.assert_array_equal(graph.torque_nm, headless.torque_nm)
    np.testing.assert_array_equal(graph.q_rad, headless.q_rad)
    # /joint_states carried the reading, not the truth the metrics use.
    measured = np.array([collector.assembler.states[s][0] for s in sorted(
        collector.assembler.states)][:200])
    assert not np.array_equal(measured, graph.q_rad)
    assert_same_metrics(run_metrics(graph, collector.assembler.phases(2.0)),
                        run_metrics(headless, spec.phases), tol=0.0)
