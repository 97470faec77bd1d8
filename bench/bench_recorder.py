"""Recorder speed: throughput, and its cost on the lockstep graph study.

    .venv/bin/python bench/bench_recorder.py [--messages 20000] [--repeats 3] [--law proposed]
        [--duration 40] [--skip-study] [--json PATH]

1. Throughput: a publisher in this process sends JointStates of 6 joints (ready CDR
   bytes, rclpy's raw publish, the contract's QoS) as fast as the recorder takes them
   (at most 500 ahead); the recorder (dualarm_msgs_util.bag.Recorder on an rclpy node),
   spun by an executor on a background thread, writes them to a bag. Messages/s from
   the first publish until the last is written.
2. Overhead (issue 4 goal: <= 5 % slower): the lockstep study as `dualarm study` runs it
   (dualarm_controller.graph_study.run_multi_process: one process per node, collector in
   the study's process; each run in a fresh process, see bench_graph.run_study) without
   and with the recorder of every graph topic beside the collector; median over
   `--repeats` of the wall time in the loop (from sim time 0.5 s to the end, start-up
   excluded) and of the whole call.
All traffic stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) on a
private domain (claimed like bench_graph.py's).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import Recorder
from dualarm_msgs_util.node_main import localhost_discovery, spin_until

N_JOINTS = 6
WAIT_S = 60.0
PERIOD_NS = 10_000_000
DOMAIN_ENV = "ROS_DOMAIN_ID"
OVERHEAD_GOAL = 0.05
#: Throughput: samples the publisher may run ahead of the recorder, and its nap when it is.
WINDOW = 500
IDLE_S = 0.0002


def _state_bytes(i: int) -> bytes:
    msg = JointState(name=[f"arm{1 + k // 3}_joint{1 + k % 3}" for k in range(N_JOINTS)],
                     position=[0.1 * i] * N_JOINTS, velocity=[0.0] * N_JOINTS,
                     effort=[0.0] * N_JOINTS)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * PERIOD_NS, 1_000_000_000)
    return serialize_message(msg)


def throughput(n: int, storage: str, folder: Path, domain: int) -> float:
    """Messages/s through publisher -> recorder -> bag file."""
    rclpy.init(args=[], domain_id=domain)
    executor = SingleThreadedExecutor()
    spinner = None
    recorder = None
    talker = None
    try:
        recorder = Recorder(Node("bench_recorder"), folder / f"throughput_{storage}",
                            [tp.JOINT_STATES], storage)
        talker = Node("bench_talker")
        pub = talker.create_publisher(JointState, tp.JOINT_STATES.name, tp.JOINT_STATES.qos)
        executor.add_node(recorder.node)
        if not spin_until(executor, lambda: pub.get_subscription_count() > 0, WAIT_S):
            raise RuntimeError("the recorder's subscription never matched")
        payloads = [_state_bytes(i) for i in range(n)]
        spinner = threading.Thread(target=executor.spin, daemon=True)
        spinner.start()
        count = recorder.counts
        start = time.perf_counter()
        name = tp.JOINT_STATES.name
        for i, data in enumerate(payloads):
            # Flow control: at most WINDOW samples ahead of the recorder, well inside the
            # contract's keep-last 1000 (a free-running burst overwrites samples the
            # recorder has not taken; a keep-all writer's publish fails once it blocks).
            while i - count[name] >= WINDOW:
                time.sleep(IDLE_S)
            pub.publish(data)
        deadline = time.monotonic() + WAIT_S
        while count[tp.JOINT_STATES.name] < n and time.monotonic() < deadline:
            time.sleep(0.001)
        elapsed = time.perf_counter() - start
        got = count[tp.JOINT_STATES.name]
        if got != n:
            raise RuntimeError(f"recorded {got} of {n} messages")
        return n / elapsed
    finally:
        executor.shutdown(5.0)
        if spinner is not None:
            spinner.join(5.0)
        if recorder is not None:
            recorder.close()
            recorder.node.destroy_node()
        if talker is not None:
            talker.destroy_node()
        rclpy.try_shutdown()


def _bench_graph():
    """bench/bench_graph.py, this script's neighbour: its domain claim and study runner."""
    here = str(Path(__file__).resolve().parent)
    if here not in sys.path:
        sys.path.insert(0, here)  # the study runs' spawned processes inherit sys.path
    import bench_graph

    return bench_graph


def lockstep_overhead(law: str, repeats: int, folder: Path, duration_s: float,
                      domain: int) -> dict:
    """Median loop and whole-call wall s without and with the recorder, messages in the
    last bag, for the graph study as `dualarm study` runs it (each run in a fresh process,
    a failed one tried again: bench_graph.run_study)."""
    from dualarm_controller.graph_study import config_for

    bg = _bench_graph()
    scenario = bg.short_scenario(duration_s, folder) if duration_s != 40.0 else None
    config = config_for(law, scenario, None, None, None)
    runs: dict[str, list[dict]] = {"plain": [], "recorded": []}
    for k in range(repeats):  # alternated, so a busy spell of the machine hits both
        for label, bag in (("plain", None), ("recorded", folder / f"study_{k}")):
            row = bg.run_study("multi", config, domain, bag)
            runs[label].append(row)
            print(f"  run {k + 1}/{repeats} {label}: loop {row['loop_wall_s']:.2f} s, "
                  f"whole {row['wall_s']:.2f} s", flush=True)

    def med(label: str, key: str) -> float:
        return statistics.median(r[key] for r in runs[label])

    loop = {label: med(label, "loop_wall_s") for label in runs}
    whole = {label: med(label, "wall_s") for label in runs}
    return {"law": law, "duration_s": duration_s, "repeats": repeats,
            "messages_in_bag": runs["recorded"][-1]["bag_messages"],
            "loop_s": loop, "whole_s": whole,
            "overhead_loop": loop["recorded"] / loop["plain"] - 1.0,
            "overhead_whole": whole["recorded"] / whole["plain"] - 1.0,
            "failed_attempts": sum(len(r["failed_attempts"]) for rows in runs.values()
                                   for r in rows),
            "goal": OVERHEAD_GOAL, "runs": runs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--law", default="proposed")
    parser.add_argument("--duration", type=float, default=40.0,
                        help="study scenario length (s; config/study_paper.yaml cut short)")
    parser.add_argument("--skip-study", action="store_true")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args()
    localhost_discovery()
    domain = _bench_graph().private_domain()
    os.environ[DOMAIN_ENV] = str(domain)  # node processes and rclpy alike
    out: dict = {"domain_id": domain, "throughput_msg_s": {}}
    folder = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    try:
        print(f"{'storage':>8} | {'messages':>8} | {'msg/s':>9}")
        print(f"{'-' * 8}-|-{'-' * 8}-|-{'-' * 9}")
        for storage in ("mcap", "sqlite3"):
            rate = throughput(args.messages, storage, folder, domain)
            out["throughput_msg_s"][storage] = rate
            print(f"{storage:>8} | {args.messages:>8} | {rate:>9.0f}", flush=True)
        if not args.skip_study:
            r = lockstep_overhead(args.law, args.repeats, folder, args.duration, domain)
            out["lockstep_overhead"] = r
            print(f"\nlockstep study ({args.law}, {args.duration:g} s, one process per node, "
                  f"median of {args.repeats}; goal <= {100 * OVERHEAD_GOAL:.0f} %), "
                  f"{r['messages_in_bag']} messages in the bag"
                  + (f", {r['failed_attempts']} failed attempts retried"
                     if r["failed_attempts"] else "") + ":")
            print(f"{'wall s':>22} | {'unrecorded':>10} | {'recorded':>8} | {'overhead':>8}")
            print(f"{'-' * 22}-|-{'-' * 10}-|-{'-' * 8}-|-{'-' * 8}")
            for key, label in (("loop", "in the loop"), ("whole", "whole call (start-up)")):
                times = r[f"{key}_s"]
                print(f"{label:>22} | {times['plain']:>10.2f} | {times['recorded']:>8.2f} | "
                      f"{100.0 * r[f'overhead_{key}']:>7.1f}%")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
        print(f"\nwrote {args.json}")
    sys.stdout.flush()


if __name__ == "__main__":
    main()
