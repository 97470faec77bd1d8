"""Benchmark the runtime's CDR codec and localhost publish->receive latency (Cyclone backend).

Usage: PYTHONPATH=ros2_ws/src/dualarm_msgs_util python bench/bench_runtime_codec.py [--n N]

Prints median microseconds per 12-joint JointState for encode/decode with the fast
hand-written codec and with cyclonedds-python's serialiser, then the latency of
publish -> callback within one process (two nodes, one executor) and the round
trip to a second process that echoes every message back (both on 127.0.0.1).
"""

from __future__ import annotations

import argparse
import fcntl
import os
import statistics
import subprocess
import sys
import textwrap
import time
from collections.abc import Callable

from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util.runtime import cdr, typesys


def _claim_domain() -> tuple[int, int]:
    """A domain id nobody else (tests, other benches) is using, held by a file lock."""
    os.makedirs("/tmp/dualarm-test-domains", exist_ok=True)
    for k in range(210):
        did = 20 + (os.getpid() + k) % 210
        fd = os.open(f"/tmp/dualarm-test-domains/{did}.lock", os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return did, fd
        except OSError:
            os.close(fd)
    raise RuntimeError("no free domain id")


def _median_us(fn: Callable[[], object], n: int, reps: int = 7) -> float:
    """Median over ``reps`` batches of the mean time per call, in microseconds."""
    samples = []
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        samples.append((time.perf_counter() - t0) / n * 1e6)
    return statistics.median(samples)


def _joint_state() -> object:
    js_cls = typesys.message_class("sensor_msgs/msg/JointState")
    msg = js_cls(name=[f"arm{a}_joint{j}" for a in (1, 2) for j in range(1, 7)],
                 position=[0.1 * i for i in range(12)], velocity=[0.01 * i for i in range(12)],
                 effort=[1.5 * i for i in range(12)])
    msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345_678_901
    return msg


def bench_codec(n: int) -> list[tuple[str, float]]:
    """Encode/decode timings."""
    js_cls = typesys.message_class("sensor_msgs/msg/JointState")
    msg = _joint_state()
    data = cdr.encode_joint_state(msg)
    assert data == msg.serialize(use_version_2=False)
    return [
        ("encode fast codec", _median_us(lambda: cdr.encode_joint_state(msg), n)),
        ("encode cyclonedds", _median_us(lambda: msg.serialize(use_version_2=False), n // 10)),
        ("decode fast codec", _median_us(lambda: cdr.decode_joint_state(data, js_cls), n)),
        ("decode cyclonedds", _median_us(lambda: js_cls.deserialize(data), n // 10)),
    ]


def _percentiles(xs: list[float]) -> tuple[float, float]:
    xs = sorted(xs)
    return statistics.median(xs), xs[min(len(xs) - 1, int(0.99 * len(xs)))]


def bench_latency(n: int, domain_id: int) -> list[tuple[str, float, float]]:
    """In-process one-way and cross-process round-trip latency (median, p99) in us."""
    js_cls = rt.message_type("sensor_msgs/msg/JointState")
    msg = _joint_state()
    rows = []
    rt.init(args=[], domain_id=domain_id)
    try:
        ex = rt.Executor()
        a, b = rt.create_node("bench_pub"), rt.create_node("bench_sub")
        got: list[int] = []
        b.create_subscription(js_cls, "/bench", lambda m: got.append(time.perf_counter_ns()),
                              rt.QOS_SYSTEM_DEFAULT)
        pub = a.create_publisher(js_cls, "/bench", rt.QOS_SYSTEM_DEFAULT)
        ex.add_node(a)
        ex.add_node(b)
        ex.spin_until(lambda: pub.get_subscription_count() == 1, 10)
        lat = []
        for _ in range(n):
            got.clear()
            t0 = time.perf_counter_ns()
            pub.publish(msg)
            ex.spin_until(lambda: bool(got), 5)
            lat.append((got[0] - t0) / 1e3)
        rows.append(("in-process publish->callback", *_percentiles(lat)))

        echo = textwrap.dedent(f"""
            from dualarm_msgs_util import runtime as rt
            rt.init(args=[], domain_id={domain_id})
            node = rt.create_node("bench_echo")
            JS = rt.message_type("sensor_msgs/msg/JointState")
            pub = node.create_publisher(JS, "/bench_pong", rt.QOS_SYSTEM_DEFAULT)
            node.create_subscription(JS, "/bench_ping", pub.publish, rt.QOS_SYSTEM_DEFAULT,
                                     raw=True)
            rt.spin(node)
        """)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
        proc = subprocess.Popen([sys.executable, "-c", echo], env=env)
        try:
            pongs: list[int] = []
            b.create_subscription(js_cls, "/bench_pong",
                                  lambda m: pongs.append(time.perf_counter_ns()),
                                  rt.QOS_SYSTEM_DEFAULT, raw=True)
            ping = a.create_publisher(js_cls, "/bench_ping", rt.QOS_SYSTEM_DEFAULT)
            ex.spin_until(lambda: ping.get_subscription_count() == 1, 20)
            wire = cdr.encode_joint_state(msg)
            for _ in range(20):  # warm up: the echo's writer must match our reader
                pongs.clear()
                ping.publish(wire)
                if ex.spin_until(lambda: bool(pongs), 1.0):
                    break
            rtt = []
            for _ in range(n):
                pongs.clear()
                t0 = time.perf_counter_ns()
                ping.publish(msg)
                if ex.spin_until(lambda: bool(pongs), 5):
                    rtt.append((pongs[0] - t0) / 1e3)
            rows.append(("cross-process round trip", *_percentiles(rtt)))
        finally:
            proc.terminate()
            proc.wait(10)
        ex.shutdown(5)
    finally:
        rt.shutdown()
    return rows


def main() -> None:
    """Run and print the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--n", type=int, default=20000, help="codec calls per batch")
    parser.add_argument("--pings", type=int, default=1000, help="latency samples")
    args = parser.parse_args()
    print(f"backend: cyclone (cyclonedds-python), python {sys.version.split()[0]}")
    print("JointState, 12 joints")
    print(f"{'codec':<34}{'median us':>12}")
    for name, us in bench_codec(args.n):
        print(f"{name:<34}{us:>12.2f}")
    did, fd = _claim_domain()
    try:
        rows = bench_latency(args.pings, did)
    finally:
        os.close(fd)
    print(f"{'latency (localhost)':<34}{'median us':>12}{'p99 us':>12}")
    for name, med, p99 in rows:
        print(f"{name:<34}{med:>12.1f}{p99:>12.1f}")


if __name__ == "__main__":
    main()
