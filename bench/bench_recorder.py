"""Recorder speed: throughput, stopping and being killed, and its cost on the lockstep study.

    .venv/bin/python bench/bench_recorder.py [--messages 20000] [--repeats 3] [--law proposed]
        [--duration 40] [--stop-repeats 5] [--skip-study] [--skip-stop] [--json PATH]

1. Throughput: a publisher in this process sends JointStates of 6 joints (ready CDR
   bytes, rclpy's raw publish, the contract's QoS) as fast as the recorder takes them
   (at most 500 ahead); the recorder (dualarm_msgs_util.bag_recorder.Recorder on an rclpy
   node), spun by an executor on a background thread, writes them to a bag. Messages/s from
   the first publish until the last is written.
2. Overhead (issue 4 goal: <= 5 % slower): the lockstep study as `dualarm study` runs it
   (dualarm_study.graph_study.run_multi_process: one process per node, collector in
   the study's process; each run in a fresh process, see bench_graph.run_study) without
   and with the recorder of every graph topic beside the collector; median over
   `--repeats` of the wall time in the loop (from sim time 0.5 s to the end, start-up
   excluded) and of the whole call.
3. Stop and kill (issue 11 goal: gone within 1 s of SIGINT/SIGTERM; after SIGKILL,
   `dualarm bag recover` keeps >= 95 % of the messages older than 1 s): `dualarm record`
   as its own process while this one publishes /clock and /joint_states at
   STREAM_HZ each; after RECORD_S the signal. Median and worst over `--stop-repeats` of
   the wall time from the signal to the process's exit, per signal and storage; for
   SIGKILL, the share of the states published more than 1 s before the kill that the
   recovered bag holds.
All traffic stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) on a
private domain (claimed like bench_graph.py's).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag_recorder import Recorder
from dualarm_msgs_util.dds import localhost_discovery
from dualarm_msgs_util.node_main import spin_until
from dualarm_msgs_util.stamps import NS_PER_S

N_JOINTS = 6
WAIT_S = 60.0
PERIOD_NS = 10_000_000
DOMAIN_ENV = "ROS_DOMAIN_ID"
OVERHEAD_GOAL = 0.05
#: Throughput: samples the publisher may run ahead of the recorder, and its nap when it is.
WINDOW = 500
IDLE_S = 0.0002
#: Stop/kill: each stream's rate (Hz), recording time before the signal (wall s), the
#: goals, and how old a sample must be at the kill to count (s).
STREAM_HZ = 1000.0
RECORD_S = 2.0
STOP_GOAL_S = 1.0
RECOVER_GOAL = 0.95
KILL_AGE_S = 1.0
EXIT_WAIT_S = 30.0
PUBLISH_NAP_S = 0.001
STREAM_PERIOD_NS = 1_000_000


def _state_bytes(i: int) -> bytes:
    msg = JointState(name=[f"arm{1 + k // 3}_joint{1 + k % 3}" for k in range(N_JOINTS)],
                     position=[0.1 * i] * N_JOINTS, velocity=[0.0] * N_JOINTS,
                     effort=[0.0] * N_JOINTS)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(i * PERIOD_NS, NS_PER_S)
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


class _Streams:
    """/clock and /joint_states at STREAM_HZ from a thread; remembers each state's send
    time (monotonic s); state i is stamped i * STREAM_PERIOD_NS."""

    def __init__(self, node: Node) -> None:
        qos = {s.name: tp.with_history(s.qos, HistoryPolicy.KEEP_ALL)
               for s in (tp.CLOCK, tp.JOINT_STATES)}
        self.clock = node.create_publisher(Clock, tp.CLOCK.name, qos[tp.CLOCK.name])
        self.states = node.create_publisher(JointState, tp.JOINT_STATES.name,
                                            qos[tp.JOINT_STATES.name])
        self.sent_at: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def matched(self) -> bool:
        return bool(self.clock.get_subscription_count() and self.states.get_subscription_count())

    def _run(self) -> None:
        t0 = time.monotonic()
        while not self._stop.is_set():
            while len(self.sent_at) < int((time.monotonic() - t0) * STREAM_HZ):
                i = len(self.sent_at)
                sec, nsec = divmod(i * STREAM_PERIOD_NS, NS_PER_S)
                clock = Clock()
                clock.clock.sec, clock.clock.nanosec = sec, nsec
                self.clock.publish(clock)
                state = JointState(name=[f"j{k}" for k in range(N_JOINTS)],
                                   position=[0.1 * i] * N_JOINTS)
                state.header.stamp.sec, state.header.stamp.nanosec = sec, nsec
                self.states.publish(state)
                self.sent_at.append(time.monotonic())
            time.sleep(PUBLISH_NAP_S)

    def __enter__(self) -> _Streams:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(WAIT_S)


def _recorded_states(bag: Path) -> set[int]:
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == tp.JOINT_STATES.name]
        return {t // STREAM_PERIOD_NS for _, t, _ in reader.messages(conns)}


def stop_and_kill(storage: str, sig: int, folder: Path, domain: int) -> float:
    """One `dualarm record` run under the streams, ended by `sig`: seconds from the signal
    to the exit (SIGINT/SIGTERM), or the share of states older than KILL_AGE_S that
    `dualarm bag recover` brings back (SIGKILL)."""
    from dualarm_study.cli import main as dualarm

    bag = Path(tempfile.mkdtemp(dir=folder)) / "run"
    proc = subprocess.Popen(
        [sys.executable, "-m", "dualarm_study.cli", "record", "--out", str(bag),
         "--domain-id", str(domain), "--storage", storage, "--topics", tp.CLOCK.name,
         tp.JOINT_STATES.name], stderr=subprocess.DEVNULL)
    rclpy.init(args=[], domain_id=domain)
    node = Node("bench_streams")
    try:
        streams = _Streams(node)
        deadline = time.monotonic() + WAIT_S
        while not streams.matched():
            if time.monotonic() > deadline or proc.poll() is not None:
                raise RuntimeError("the recorder's readers never matched")
            time.sleep(0.05)
        with streams:
            time.sleep(RECORD_S)
            signalled = time.monotonic()
            proc.send_signal(sig)
            proc.wait(EXIT_WAIT_S)
            stopped_s = time.monotonic() - signalled
            sent_at = list(streams.sent_at)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        node.destroy_node()
        rclpy.try_shutdown()
    if sig != signal.SIGKILL:
        if proc.returncode != 128 + sig:
            raise RuntimeError(f"dualarm record exited {proc.returncode} after {sig.name}")
        return stopped_s
    with contextlib.redirect_stdout(io.StringIO()):
        if dualarm(["bag", "recover", str(bag)]) != 0:
            raise RuntimeError(f"dualarm bag recover {bag} failed")
    old = {i for i, t in enumerate(sent_at) if t < signalled - KILL_AGE_S}
    return len(old & _recorded_states(bag)) / len(old)


def stop_table(repeats: int, folder: Path, domain: int) -> dict:
    """Medians and worst cases of stop_and_kill per storage and signal."""
    out: dict = {}
    print(f"\ndualarm record under /clock + /joint_states at {STREAM_HZ:.0f} Hz each, "
          f"signal after {RECORD_S:g} s, {repeats} runs (goals: exit <= {STOP_GOAL_S:g} s; "
          f">= {100 * RECOVER_GOAL:.0f} % of the states older than {KILL_AGE_S:g} s "
          "recovered):")
    print(f"{'storage':>8} | {'signal':>7} | {'median':>12} | {'worst':>12}")
    print(f"{'-' * 8}-|-{'-' * 7}-|-{'-' * 12}-|-{'-' * 12}")
    for storage in ("mcap", "sqlite3"):
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            values = [stop_and_kill(storage, sig, folder, domain) for _ in range(repeats)]
            key = f"{storage}_{sig.name}"
            if sig == signal.SIGKILL:
                out[f"{key}_recovered_fraction"] = values
                med, worst = statistics.median(values), min(values)
                cells = (f"{100 * med:10.1f} %", f"{100 * worst:10.1f} %")
            else:
                out[f"{key}_exit_s"] = values
                med, worst = statistics.median(values), max(values)
                cells = (f"{med:10.3f} s", f"{worst:10.3f} s")
            print(f"{storage:>8} | {sig.name:>7} | {cells[0]:>12} | {cells[1]:>12}", flush=True)
    return out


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
    bg = _bench_graph()
    scenario = bg.short_scenario(duration_s, folder) if duration_s != 40.0 else None
    runs: dict[str, list[dict]] = {"plain": [], "recorded": []}
    for k in range(repeats):  # alternated, so a busy spell of the machine hits both
        for label, bag in (("plain", None), ("recorded", folder / f"study_{k}")):
            row = bg.run_study("multi", law, scenario, domain, bag)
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
    parser.add_argument("--stop-repeats", type=int, default=5,
                        help="runs per storage and signal in the stop/kill table")
    parser.add_argument("--skip-study", action="store_true")
    parser.add_argument("--skip-stop", action="store_true", help="no stop/kill table")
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
        if not args.skip_stop:
            out["stop_and_kill"] = stop_table(args.stop_repeats, folder, domain)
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
