"""Recorder speed: throughput, and its cost on the lockstep graph study.

    .venv/bin/python bench/bench_recorder.py [--messages 20000] [--repeats 3] [--law proposed]

1. Throughput: a publisher in this process sends JointStates of 6 joints (ready CDR
   bytes) as fast as it can; the recorder, spun on a background executor thread,
   writes them to a bag. Messages/s from the first publish until the last is written.
2. Overhead (issue 4 goal: <= 5 % slower): the in-process lockstep study
   (dualarm_controller.graph_study.run_in_process) without and with a recorder of
   every graph topic on the same executor; median wall time of `--repeats` runs.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import Recorder
from dualarm_msgs_util.runtime import typesys

N_JOINTS = 6
WAIT_S = 60.0
PERIOD_NS = 10_000_000
DOMAIN_ENV = "ROS_DOMAIN_ID"
DEFAULT_DOMAIN = 77


def _domain() -> int:
    return int(os.environ.get(DOMAIN_ENV) or DEFAULT_DOMAIN)


def _state_bytes(i: int) -> bytes:
    store = typesys.typestore()
    sec, nsec = divmod(i * PERIOD_NS, 1_000_000_000)
    t = store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)
    msg = store.types["sensor_msgs/msg/JointState"](
        header=store.types["std_msgs/msg/Header"](stamp=t, frame_id=""),
        name=[f"arm{1 + k // 3}_joint{1 + k % 3}" for k in range(N_JOINTS)],
        position=np.full(N_JOINTS, 0.1 * i), velocity=np.zeros(N_JOINTS),
        effort=np.zeros(N_JOINTS))
    return bytes(store.serialize_cdr(msg, tp.JOINT_STATES.ros_type))


def throughput(n: int, storage: str, folder: Path) -> float:
    """Messages/s through publisher -> recorder -> bag file."""
    rt.init(args=[], domain_id=_domain())
    try:
        ex = rt.Executor()
        node = rt.create_node("bench_recorder")
        recorder = Recorder(node, folder / f"throughput_{storage}", [tp.JOINT_STATES], storage)
        talker = rt.create_node("bench_talker")
        pub = talker.create_publisher(rt.message_type(tp.JOINT_STATES.ros_type),
                                      tp.JOINT_STATES.name, tp.JOINT_STATES.qos)
        ex.add_node(node)
        ex.add_node(talker)
        if not ex.spin_until(lambda: pub.get_subscription_count() > 0, WAIT_S):
            raise RuntimeError("the recorder's subscription never matched")
        payloads = [_state_bytes(i) for i in range(n)]
        ex.spin_in_background()
        start = time.perf_counter()
        for data in payloads:
            pub.publish(data)
        deadline = time.monotonic() + WAIT_S
        while recorder.counts[tp.JOINT_STATES.name] < n and time.monotonic() < deadline:
            time.sleep(0.001)
        elapsed = time.perf_counter() - start
        got = recorder.counts[tp.JOINT_STATES.name]
        ex.shutdown(5.0)
        recorder.close()
        if got != n:
            raise RuntimeError(f"recorded {got} of {n} messages")
        return n / elapsed
    finally:
        rt.shutdown()


def lockstep_overhead(law: str, repeats: int, folder: Path) -> tuple[float, float, int]:
    """(median wall s without, with the recorder, messages in the last bag) for the graph
    study as `dualarm study` runs it: one process per node, recorder beside the collector."""
    from dualarm_controller.graph_study import config_for, run_multi_process
    from dualarm_msgs_util.bag import read_bag

    config = config_for(law, None, None, None, None)
    run_multi_process(config, _domain())  # warm-up: imports, models, first-run caches
    plain, recorded, count = [], [], 0
    for k in range(repeats):
        t0 = time.perf_counter()
        run_multi_process(config, _domain())
        plain.append(time.perf_counter() - t0)
        bag = folder / f"study_{k}"
        t0 = time.perf_counter()
        run_multi_process(config, _domain(), bag_dir=bag)
        recorded.append(time.perf_counter() - t0)
        count = len(read_bag(bag).messages)
    return statistics.median(plain), statistics.median(recorded), count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=20000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--law", default="proposed")
    parser.add_argument("--skip-study", action="store_true")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    try:
        print(f"{'storage':>8} | {'messages':>8} | {'msg/s':>9}")
        print(f"{'-' * 8}-|-{'-' * 8}-|-{'-' * 9}")
        for storage in ("mcap", "sqlite3"):
            rate = throughput(args.messages, storage, folder)
            print(f"{storage:>8} | {args.messages:>8} | {rate:>9.0f}")
        if args.skip_study:
            return
        try:
            import dualarm_controller.graph_study  # noqa: F401
        except ImportError:
            print("\nlockstep study overhead: dualarm_controller.graph_study not available")
            return
        rows = [("graph topics", *lockstep_overhead(args.law, args.repeats, folder))]
        print(f"\nlockstep study ({args.law}, one process per node, median of "
              f"{args.repeats}; goal <= 5 %):")
        print(f"{'recorded topics':>15} | {'unrecorded s':>12} | {'recorded s':>10} | "
              f"{'overhead':>8} | {'messages':>8}")
        print(f"{'-' * 15}-|-{'-' * 12}-|-{'-' * 10}-|-{'-' * 8}-|-{'-' * 8}")
        for label, plain, rec, count in rows:
            print(f"{label:>15} | {plain:>12.2f} | {rec:>10.2f} | "
                  f"{100.0 * (rec / plain - 1.0):>7.1f}% | {count:>8}")
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    sys.stdout.flush()


if __name__ == "__main__":
    main()
