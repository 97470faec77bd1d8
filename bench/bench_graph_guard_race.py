"""Stress for the graph guard's start-up refusal: does it name the other simulator?

A writer's endpoint and its node's name reach rmw in separate discovery messages; a
refusal decided in between named "a node still being discovered". The gap is short
(milliseconds), so this widens it: the other writer lives in a process run at the
lowest priority (``nice``), which on a busy machine answers discovery late. Run it
beside some load (e.g. two ``python -c "while True: pass"``); it prints how each of
``--runs`` simulator start-ups reported the other writer, and the median start-up
time.

    .venv/bin/python bench/bench_graph_guard_race.py [--runs 10] [--nice 19]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dualarm_msgs_util.dds import localhost_discovery
from dualarm_msgs_util.domains import BENCH_DOMAINS, claim_domain_id, release_domain_id
from dualarm_msgs_util.graph_guard import UNNAMED

REPO = Path(__file__).resolve().parents[1]
#: The simulator's parameter files: the description, and the controller file's rate_hz.
ROBOT_ARGS = ["--ros-args", "--params-file", str(REPO / "config" / "dualarm.yaml"),
              "--params-file", str(REPO / "config" / "controller.yaml")]
#: A simulator that has not refused after this long (wall s) missed the other graph.
RUN_TIMEOUT_S = 60.0
#: Says "ready" once its /joint_states writer exists, then waits to be killed.
INTRUDER = """
import time
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from dualarm_msgs_util import topics
rclpy.init()
node = Node("other_simulator")
node.create_publisher(JointState, topics.JOINT_STATES.name, topics.JOINT_STATES.qos)
print("ready", flush=True)
while True:
    time.sleep(1.0)
"""


def classify(done: subprocess.CompletedProcess) -> str:
    if done.returncode == 2 and "/other_simulator" in done.stderr:
        return "named"
    if UNNAMED in done.stderr:
        return "unnamed"
    return f"other (status {done.returncode})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--nice", type=int, default=19, help="the other writer's niceness")
    args = parser.parse_args()
    localhost_discovery()
    domain, lock = claim_domain_id(BENCH_DOMAINS)
    log_dir = tempfile.mkdtemp(prefix="graph_guard_race_")
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_LOG_DIR": log_dir}
    intruder = subprocess.Popen(["nice", "-n", str(args.nice), sys.executable, "-c", INTRUDER],
                                env=env, stdout=subprocess.PIPE, text=True)
    counts: dict[str, int] = {}
    times_s = []
    try:
        intruder.stdout.readline()
        for _ in range(args.runs):
            start = time.monotonic()
            try:
                done = subprocess.run([sys.executable, "-m", "dualarm_sim.simulator_node",
                                       *ROBOT_ARGS, "-p", "mode:=realtime"], cwd=REPO,
                                      env=env, capture_output=True, text=True,
                                      timeout=RUN_TIMEOUT_S)
                verdict = classify(done)
            except subprocess.TimeoutExpired:
                verdict = "no refusal"
            times_s.append(time.monotonic() - start)
            counts[verdict] = counts.get(verdict, 0) + 1
            print(f"{verdict:>10}  {times_s[-1]:.1f} s", flush=True)
    finally:
        intruder.kill()  # rclpy's SIGTERM handler would leave its sleep loop running
        intruder.wait()
        release_domain_id(lock)
    print(f"domain {domain}, {args.runs} runs: "
          f"{', '.join(f'{k} {v}' for k, v in sorted(counts.items()))}; "
          f"median start-up to verdict {statistics.median(times_s):.1f} s")


if __name__ == "__main__":
    main()
