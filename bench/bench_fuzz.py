"""The fuzz test's longer form: a hostile neighbour against the graph, many seeds.

    .venv/bin/python bench/bench_fuzz.py [--seeds 1,2,3] [--messages 2000] [--requests 200]
                                         [--modes realtime,lockstep]

For each mode and seed: the graph's three nodes in their own processes (the fault-free
paper scenario), then `--messages` malformed messages on every topic each node
subscribes to and `--requests` random SetParameters requests per node (after every
numeric parameter at the edges of its range), then the parameters put back
(dualarm_study.hostile). Reports per run whether every node is alive, the state and
answer rates over 2 s afterwards (realtime: 100 Hz expected; lockstep: as fast as the
graph goes), how long the attack took, and any internal error a guard caught (a bug).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import rclpy

from dualarm_msgs_util.dds import localhost_discovery
from dualarm_msgs_util.domains import BENCH_DOMAINS, claim_domain_id, release_domain_id
from dualarm_study.hostile import FuzzGraph

WINDOW_S = 2.0


def one_run(mode: str, seed: int, messages: int, requests: int) -> dict:
    domain, fd = claim_domain_id(BENCH_DOMAINS)
    rclpy.init(args=[], domain_id=domain)
    try:
        with tempfile.TemporaryDirectory(prefix="bench_fuzz_") as folder:
            with FuzzGraph(Path(folder), domain, mode, seed=seed) as graph:
                started = time.perf_counter()
                sent = graph.fuzz_topics(graph.subscribed_topics(), messages)
                graph.fuzz_parameters(requests)
                attack_s = time.perf_counter() - started
                graph.restore_parameters()
                rates = graph.rates(WINDOW_S)
                logs = graph.logs(full=True)
                return {"mode": mode, "seed": seed, "topics": len(sent),
                        "messages": sum(sent.values()), "attack_s": attack_s,
                        "dead": graph.dead(), "states_hz": rates.states_hz,
                        "answers_hz": rates.answers_hz,
                        "internal_errors": logs.count("internal error in ")}
    finally:
        rclpy.try_shutdown()
        release_domain_id(fd)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1,2,3")
    parser.add_argument("--messages", type=int, default=2000, help="per topic")
    parser.add_argument("--requests", type=int, default=200, help="per node")
    parser.add_argument("--modes", default="realtime,lockstep")
    args = parser.parse_args()
    localhost_discovery()
    os.environ.pop("ROS_DOMAIN_ID", None)
    rows = []
    for mode in args.modes.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            row = one_run(mode, seed, args.messages, args.requests)
            rows.append(row)
            print(f"{mode:>8} seed {seed}: {row['messages']} messages on {row['topics']} topics "
                  f"and {3 * args.requests} requests in {row['attack_s']:.1f} s; dead "
                  f"{row['dead'] or 'none'}; after: states {row['states_hz']:.0f} Hz, answered "
                  f"{row['answers_hz']:.0f} Hz; internal errors {row['internal_errors']}",
                  flush=True)
    ok = all(not r["dead"] and not r["internal_errors"] for r in rows)
    print("every node alive and no internal error in every run" if ok else "FAILURES above")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
