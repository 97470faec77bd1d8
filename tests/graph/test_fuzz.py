"""A hostile neighbour cannot stop the graph (#22): every node, each in its own process,
gets a few hundred randomly malformed messages on every topic it subscribes to (found
through the graph API, so a topic added later is fuzzed too) and random SetParameters
requests; afterwards every node is alive, the simulator still publishes at 100 Hz, the
controller answers every state and the scenario node answers parameter requests. The
longer form is bench/bench_fuzz.py (more messages, seeds and modes)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from dualarm_study.hostile import FUZZED_NODES, FuzzGraph

#: Per topic, and per node for parameter requests (the suite's budget; the bench sends more).
MESSAGES_PER_TOPIC = 200
REQUESTS_PER_NODE = 40
SEED = int(os.environ.get("DUALARM_FUZZ_SEED", "22"))
#: After the fuzz, the rates are counted over this much wall time (s).
CHECK_WINDOW_S = 2.0
#: The share of the nominal 100 Hz a loaded 2-core machine must still deliver.
MIN_RATE_SHARE = 0.9


@pytest.mark.parametrize("mode", ["realtime"])
def test_no_message_or_parameter_request_stops_a_node(tmp_path: Path, ros_domain: int,
                                                      mode: str) -> None:
    with FuzzGraph(tmp_path, ros_domain, mode, seed=SEED) as graph:
        found = graph.subscribed_topics()
        for node in FUZZED_NODES:
            assert found.get(node), f"{node} subscribes to nothing? {found}"
        sent = graph.fuzz_topics(found, MESSAGES_PER_TOPIC)
        answered = graph.fuzz_parameters(REQUESTS_PER_NODE)
        graph.restore_parameters()
        assert graph.dead() == [], graph.logs()
        started = time.monotonic()
        rates = graph.rates(CHECK_WINDOW_S)
        assert time.monotonic() - started < 3 * CHECK_WINDOW_S
        assert graph.dead() == [], graph.logs()
        nominal = graph.rate_hz
        assert rates.states_hz >= MIN_RATE_SHARE * nominal, (rates, graph.logs())
        assert rates.answers_hz >= MIN_RATE_SHARE * nominal, (rates, graph.logs())
        assert graph.parameters_answer("scenario")
        # Every refusal was an expected one: no guard caught a bug.
        assert "internal error" not in graph.logs(full=True), graph.logs()
        assert sum(sent.values()) >= MESSAGES_PER_TOPIC * len(sent)
        assert answered == REQUESTS_PER_NODE * len(FUZZED_NODES)
