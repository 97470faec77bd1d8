"""Soak (issue 11): the realtime graph for minutes, recorded, with a hostile publisher.

    .venv/bin/python bench/bench_soak.py [--duration 600] [--hostile-hz 1000] [--json PATH]

Scenario, controller and simulator run as processes (`dualarm up`'s way), `dualarm
record` records every graph topic to mcap, and this process publishes garbage at
--hostile-hz: effort commands with unknown joints, missing joints, NaN and inf values,
stale and future stamps, and malformed fault messages, in turn. The simulator is told
to expect the hostile node as a second command writer (max_command_writers = 2): the
soak tests its command gate, not its second-graph guard.

Reports, against the goals of the issue: states lost (0), node crashes (0), RSS growth
per node from the first minute to the end (< 5 MB), log lines per node (bounded: a
line per reason per second at most), and the bag's message count against what this
process received. Not run in CI (10 minutes).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_graph import _meta, private_domain, status_mb  # noqa: E402

from dualarm_msgs_util import topics  # noqa: E402
from dualarm_msgs_util.dds import localhost_discovery  # noqa: E402
from dualarm_msgs_util.stamps import NS_PER_S as NS
from dualarm_study.graph_study import lockstep_parameters  # noqa: E402
from dualarm_study.node_processes import spawn_nodes, stop_processes  # noqa: E402
from dualarm_study.spec import load_spec  # noqa: E402

RSS_GROWTH_GOAL_MB = 5.0
#: RSS is compared from this long after start (allocators and caches settle first).
RSS_BASELINE_AFTER_S = 60.0
RSS_SAMPLE_EVERY_S = 5.0
STARTUP_TIMEOUT_S = 60.0
#: After the soak, how long the recorder may take to stop (its goal is 1 s).
RECORDER_STOP_TIMEOUT_S = 10.0


def hostile_messages(joints: list[str], now_ns: int):
    """One bad message of each kind, in turn: (topic, message)."""
    from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue
    from sensor_msgs.msg import JointState

    def fault(name: str, value: ParameterValue) -> ParameterEvent:
        return ParameterEvent(node="/hostile", changed_parameters=[Parameter(name=name,
                                                                             value=value)])

    def command(names, efforts, stamp_ns):
        msg = JointState(name=list(names), effort=[float(x) for x in efforts])
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(max(stamp_ns, 0), NS)
        return msg

    zeros = [0.0] * len(joints)
    return [
        (topics.EFFORT_COMMANDS.name, command(joints[:-1] + ["intruder_joint"], zeros, now_ns)),
        (topics.EFFORT_COMMANDS.name, command(joints[:-1], zeros[:-1], now_ns)),
        (topics.EFFORT_COMMANDS.name, command(joints, [math.nan] + zeros[1:], now_ns)),
        (topics.EFFORT_COMMANDS.name, command(joints, [math.inf] + zeros[1:], now_ns)),
        (topics.EFFORT_COMMANDS.name, command(joints, [1e12] * len(joints), now_ns - 14 * NS)),
        (topics.EFFORT_COMMANDS.name, command(joints, [1e12] * len(joints), now_ns + 2 * NS)),
        (topics.FAULTS.name, fault("direction.arm1_joint1", ParameterValue(
            type=ParameterType.PARAMETER_STRING, string_value="reversed"))),
        (topics.FAULTS.name, fault("not a fault", ParameterValue(
            type=ParameterType.PARAMETER_DOUBLE, double_value=math.nan))),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="soak length (wall s)")
    parser.add_argument("--hostile-hz", type=float, default=1000.0)
    parser.add_argument("--law", default="proposed")
    parser.add_argument("--json", help="write the numbers there as well")
    args = parser.parse_args()

    import rclpy
    from rcl_interfaces.msg import ParameterEvent
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    localhost_discovery()
    domain = private_domain()
    work = Path(tempfile.mkdtemp(prefix="bench_soak_"))
    spec = load_spec()
    params = lockstep_parameters(spec, args.law)
    params["simulator"].update(mode="realtime", wait_for_scenario=False, stop_after_s=0.0,
                               max_command_writers=2)
    params["controller"]["min_command_subscribers"] = 0
    rate_hz = float(params["/**"]["rate_hz"])
    period_ns = int(round(NS / rate_hz))
    logs = work / "logs"
    logs.mkdir()
    bag = work / "bag"
    procs = spawn_nodes(params, domain, logs)
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    with (logs / "recorder.log").open("w") as log:
        recorder = subprocess.Popen(
            [sys.executable, "-m", "dualarm_study.cli", "record", "--out", str(bag),
             "--domain-id", str(domain)], env=env, stdout=log, stderr=subprocess.STDOUT)
    rclpy.init(args=[], domain_id=domain)
    node = Node("soak_probe")
    stamps: list[int] = []
    sim_now = {"ns": 0}

    def on_state(msg: JointState) -> None:
        t = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        stamps.append(t)
        sim_now["ns"] = t

    node.create_subscription(JointState, topics.JOINT_STATES.name, on_state,
                             topics.JOINT_STATES.qos)
    node.create_subscription(Clock, topics.CLOCK.name, lambda m: None, topics.CLOCK.qos)
    pubs = {topics.EFFORT_COMMANDS.name: node.create_publisher(
                JointState, topics.EFFORT_COMMANDS.name, topics.EFFORT_COMMANDS.qos),
            topics.FAULTS.name: node.create_publisher(ParameterEvent, topics.FAULTS.name,
                                                      topics.FAULTS.qos)}
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    everyone = [*procs, ("recorder", recorder)]
    crashes: list[str] = []
    rss: dict[str, list[tuple[float, float]]] = {name: [] for name, _ in everyone}
    hostile_sent = 0
    try:
        deadline = time.monotonic() + STARTUP_TIMEOUT_S
        while len(stamps) < 2 * rate_hz:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise SystemExit(f"the graph did not come up in {STARTUP_TIMEOUT_S:g} s "
                                 f"(logs in {logs})")
        joints = list(spec.model.joint_names)
        first = len(stamps)
        started = time.monotonic()
        next_rss = started
        next_bad = started
        i = 0
        last_report = started
        while (now := time.monotonic()) - started < args.duration:
            executor.spin_once(timeout_sec=0.0005)
            while next_bad <= now:
                batch = hostile_messages(joints, sim_now["ns"])
                topic, msg = batch[i % len(batch)]
                pubs[topic].publish(msg)
                hostile_sent += 1
                i += 1
                next_bad += 1.0 / args.hostile_hz
            if now >= next_rss:
                for name, proc in everyone:
                    if proc.poll() is not None:
                        if not any(c.startswith(name) for c in crashes):
                            crashes.append(f"{name} exited with {proc.returncode} at "
                                           f"{now - started:.0f} s")
                        continue
                    mb = status_mb(proc.pid, "VmRSS")
                    if mb is not None:
                        rss[name].append((now - started, mb))
                next_rss += RSS_SAMPLE_EVERY_S
            if now - last_report >= 30.0:
                last_report = now
                print(f"  soak: {now - started:.0f} / {args.duration:.0f} s, "
                      f"{len(stamps) - first} states, {hostile_sent} hostile messages",
                      file=sys.stderr, flush=True)
        soak_stamps = np.array(stamps[first:], dtype=np.int64)
    finally:
        t0 = time.monotonic()
        recorder.send_signal(signal.SIGINT)
        try:
            recorder.wait(RECORDER_STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            recorder.kill()
            recorder.wait()
        recorder_stop_s = time.monotonic() - t0
        stop_processes(procs)
        executor.shutdown(5.0)
        node.destroy_node()
        rclpy.try_shutdown()

    expected = int((soak_stamps[-1] - soak_stamps[0]) // period_ns) + 1
    unique = np.unique(soak_stamps)
    lost = expected - unique.size
    growth = {}
    for name, samples in rss.items():
        settled = [mb for t, mb in samples if t >= min(RSS_BASELINE_AFTER_S, args.duration / 2)]
        growth[name] = (settled[-1] - settled[0]) if len(settled) >= 2 else None
    log_lines = {p.stem: sum(1 for _ in p.open(errors="replace")) for p in logs.glob("*.log")}
    bag_counts = bag_message_counts(bag)
    all_states = len(stamps)
    result = {
        "duration_s": args.duration, "hostile_hz": args.hostile_hz,
        "hostile_messages": hostile_sent, "law": args.law,
        "states_received": int(unique.size), "states_expected": expected, "states_lost": lost,
        "crashes": crashes,
        "rss_mb_first_last": {n: (s[0][1], s[-1][1]) if s else None for n, s in rss.items()},
        "rss_growth_mb": growth,
        "log_lines": log_lines,
        "log_lines_per_min": {n: c / (args.duration / 60.0) for n, c in log_lines.items()},
        "recorder_stop_s": recorder_stop_s,
        "recorder_exit": recorder.returncode,
        "bag_counts": bag_counts,
        "states_received_by_probe_total": all_states,
        "meta": _meta(domain), "work_dir": str(work),
    }
    print_soak(result)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")


def bag_message_counts(bag: Path) -> dict[str, int] | str:
    from rosbags.rosbag2 import Reader

    try:
        with Reader(bag) as reader:
            counts: dict[str, int] = {}
            for c in reader.connections:
                counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            return counts
    except Exception as exc:  # noqa: BLE001 - any failure to read is the finding
        return f"unreadable: {exc}"


def print_soak(r: dict) -> None:
    print(f"\nsoak: {r['duration_s']:.0f} s realtime, hostile publisher "
          f"{r['hostile_hz']:g} Hz ({r['hostile_messages']} messages)")
    rows = [
        ("states lost (goal 0)", f"{r['states_lost']} of {r['states_expected']}"),
        ("crashes (goal 0)", ", ".join(r["crashes"]) or "0"),
        ("RSS growth (goal < 5 MB)", ", ".join(
            f"{n} {g:+.1f}" if g is not None else f"{n} ?"
            for n, g in r["rss_growth_mb"].items())),
        ("log lines per minute", ", ".join(f"{n} {v:.0f}"
                                           for n, v in r["log_lines_per_min"].items())),
        ("recorder stop after SIGINT", f"{r['recorder_stop_s']:.2f} s, exit "
                                       f"{r['recorder_exit']}"),
    ]
    counts = r["bag_counts"]
    if isinstance(counts, dict):
        rows.append(("bag /joint_states vs received",
                     f"{counts.get(topics.JOINT_STATES.name, 0)} vs "
                     f"{r['states_received_by_probe_total']}"))
        rows.append(("bag topics", ", ".join(f"{t} {n}" for t, n in sorted(counts.items()))))
    else:
        rows.append(("bag", counts))
    for label, value in rows:
        print(f"{label:>30} | {value}")


if __name__ == "__main__":
    main()
