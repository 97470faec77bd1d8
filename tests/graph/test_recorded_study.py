"""A lockstep study recorded to a bag: nothing lost, and the bag tells the same story."""

from __future__ import annotations

import json

import numpy as np

from dualarm_msgs_util import topics
from dualarm_msgs_util.bag import read_bag
from dualarm_study.analysis.from_bag import load_run
from dualarm_study.analysis.metrics import run_metrics
from dualarm_study.graph_study import run_in_process
from dualarm_study.spec import load_spec

from .scenarios import short_scenario

PERIOD_NS = 10_000_000


def test_recorded_lockstep_run_is_complete_and_reproduces_the_live_metrics(tmp_path,
                                                                           domain_id):
    scenario = short_scenario(tmp_path, duration_s=3.0)
    bag = tmp_path / "bag"
    collector = run_in_process(load_spec(scenario), "proposed", domain_id, bag_dir=bag)
    contents = read_bag(bag)
    counts = {name: len(contents.of(name)) for name in contents.topics}
    periods = 300
    for name in (topics.JOINT_STATES.name, topics.EFFORT_COMMANDS.name,
                 topics.CONTROLLER_INTERNALS.name, topics.GROUND_TRUTH.name, topics.CLOCK.name):
        assert counts[name] == periods, f"{name}: {counts[name]} messages for {periods} periods"
    stamps = [t for t, _ in contents.of(topics.JOINT_STATES.name)]
    assert np.array_equal(np.diff(stamps), np.full(periods - 1, PERIOD_NS))
    assert counts[topics.FAULTS.name] == len(collector.assembler.fault_messages) == 3
    assert counts[topics.SCHEDULE.name] == 1  # the whole schedule again, in one message

    live = run_metrics(collector.assembler.samples(), collector.assembler.phases(3.0))
    run = load_run(bag)
    from_bag = run_metrics(run.samples, run.phases)
    assert json.dumps(from_bag, sort_keys=True) == json.dumps(live, sort_keys=True)
