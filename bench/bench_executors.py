"""Round trip between two processes through rclpy, per executor (what the lockstep loop pays).

    .venv/bin/python bench/bench_executors.py [--rounds 2000]

A JointState goes to an echo process and back, one at a time; the median round trip
is printed for rclpy's SingleThreadedExecutor and its EventsExecutor (rclpy.experimental)
on the echo side, each measured in the same run. Traffic stays on localhost, on a
private domain.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

ECHO = r"""
import sys, rclpy
from rclpy.node import Node
from rclpy.executors import SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
rclpy.init()
node = Node("echo")
pub = node.create_publisher(JointState, "/bench_pong", 10)
node.create_subscription(JointState, "/bench_ping", pub.publish, 10)
executor = EventsExecutor() if sys.argv[1] == "events" else SingleThreadedExecutor()
executor.add_node(node)
try:
    while rclpy.ok():
        executor.spin_once(timeout_sec=0.1)
except Exception:
    pass
"""


def round_trips(kind: str, rounds: int, domain: int) -> list[float]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    echo = subprocess.Popen([sys.executable, "-c", ECHO, kind], env=env)
    rclpy.init(domain_id=domain)
    try:
        node = Node("bench_ping")
        got: list[int] = []
        pub = node.create_publisher(JointState, "/bench_ping", 10)
        node.create_subscription(JointState, "/bench_pong", lambda m: got.append(1), 10)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        deadline = time.monotonic() + 30
        while pub.get_subscription_count() == 0 or not node.count_publishers("/bench_pong"):
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError("echo process not discovered")
        msg = JointState(name=[f"j{i}" for i in range(6)], position=[0.1] * 6)
        out = []
        for _ in range(rounds):
            n = len(got)
            t0 = time.perf_counter()
            pub.publish(msg)
            while len(got) == n:
                executor.spin_once(timeout_sec=1.0)
            out.append(time.perf_counter() - t0)
        return out[rounds // 10:]
    finally:
        rclpy.try_shutdown()
        echo.terminate()
        echo.wait(10)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=2000)
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = 220 + os.getpid() % 10
    print("echo executor          median round trip (us)   p90 (us)")
    for kind in ("single_threaded", "events"):
        rt = round_trips(kind, args.rounds, domain)
        p90 = statistics.quantiles(rt, n=10)[-1]
        print(f"{kind:22s} {statistics.median(rt) * 1e6:14.0f} {p90 * 1e6:18.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
