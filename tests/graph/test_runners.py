"""One runner interface: `runner.run_laws` over the node graph and headless writes the
same metrics.json, but for what only a graph has and the timings."""

from __future__ import annotations

from dualarm_study.experiment import HeadlessRunner
from dualarm_study.graph_study import GraphRunner
from dualarm_study.runner import run_laws
from dualarm_study.spec import load_spec

from .same_metrics import assert_same_metrics
from .scenarios import short_scenario

LAWS = ["proposed", "ssmc"]
#: Wall-clock entries: they differ between any two runs.
TIMINGS = ("wall_time_s", "realtime_factor", "created")


def test_graph_and_headless_runners_write_the_same_metrics(tmp_path, domain_id):
    spec = load_spec(short_scenario(tmp_path, duration_s=2.0))
    graph = run_laws(spec, LAWS, GraphRunner(tmp_path / "graph", domain_id, in_process=True),
                     tmp_path / "graph", figures=False)
    headless = run_laws(spec, LAWS, HeadlessRunner(), tmp_path / "headless", figures=False)
    for law in LAWS:  # what only the graph runner knows
        assert graph[law].pop("bag") == str(tmp_path / "graph" / "bags" / law)
        assert graph[law].pop("loop_wall_time_s") > 0.0
        assert graph[law]["realtime_factor"] > 0.0 and headless[law]["realtime_factor"] > 0.0
    assert graph["meta"].pop("graph")["processes"] == "in-process"
    for metrics in (graph, headless):
        for entry in metrics.values():
            for key in TIMINGS:
                entry.pop(key, None)
    assert_same_metrics(graph, headless)
