"""Node-graph benchmarks (issue 3): lockstep speed, realtime timing, node memory.

    .venv/bin/python bench/bench_graph.py lockstep [--duration 40] [--repeats 1]
    .venv/bin/python bench/bench_graph.py realtime [--duration 60]

lockstep: the study over DDS with each node in its own process (and all in this
process), as a ratio of simulated to wall time, plus each node's peak RSS.
realtime: the 100 Hz wall-clock loop observed from another process: clock drift,
period error p50/p99, state -> command latency p50/p99, states and commands lost.
All traffic stays on 127.0.0.1 on a private domain.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from dualarm_controller.graph_study import (
    NODE_PROCESSES,
    GraphStudyConfig,
    _executable,
    config_for,
    ros_args,
    run_in_process,
    run_multi_process,
    start_node_processes,
    stop_processes,
)
from dualarm_msgs_util import runtime as rt
from dualarm_msgs_util import topics

NS = 1_000_000_000


def peak_rss_mb(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def short_scenario(duration_s: float) -> str:
    text = Path("config/study_paper.yaml").read_text()
    out = Path(tempfile.mkdtemp()) / "scenario.yaml"
    text = text.replace("duration_s: 40.0", f"duration_s: {duration_s}")
    out.write_text(text)
    return str(out)


def bench_lockstep(duration_s: float, repeats: int, law: str) -> None:
    scenario = short_scenario(duration_s) if duration_s != 40.0 else "config/study_paper.yaml"
    config = GraphStudyConfig(law=law, scenario_file=str(Path(scenario).resolve()))
    domain = 150 + os.getpid() % 50
    rows = []
    for label, runner in (("one process per node", run_multi_process),
                          ("all nodes in one process", run_in_process)):
        walls, sims = [], []
        for _ in range(repeats):
            started = time.perf_counter()
            collector = runner(config, domain)
            walls.append(time.perf_counter() - started)
            sims.append(len(collector.assembler.complete_stamps()) / config.rate_hz)
        wall = statistics.median(walls)
        rows.append((label, statistics.median(sims), wall))
    print(f"lockstep study over DDS, law {law} (wall time includes start-up)")
    print(f"{'graph':>26} | {'sim s':>6} | {'wall s':>7} | {'x real time':>11}")
    for label, sim, wall in rows:
        print(f"{label:>26} | {sim:6.1f} | {wall:7.2f} | {sim / wall:11.1f}")
    # Peak RSS of each node process over a short run.
    procs = start_node_processes(GraphStudyConfig(law=law, scenario_file=config.scenario_file),
                                 domain)
    rt.init(args=[], domain_id=domain)
    from dualarm_controller.graph_study import StudyCollector, _spin_collector

    executor = rt.Executor()
    collector = StudyCollector(config)
    executor.add_node(collector.node)
    try:
        _spin_collector(executor, collector, None, "rss run")
        rss = {name: peak_rss_mb(proc.pid) for name, proc in procs}
    finally:
        stop_processes(procs)
        executor.shutdown(5.0)
        rt.shutdown()
    print("peak RSS per node (MB): " + ", ".join(f"{k} {v:.0f}" for k, v in rss.items()))


def bench_realtime(duration_s: float, law: str) -> None:
    import subprocess

    study = config_for(law, None, None, None, None)
    params = study.node_parameters()
    params["simulator"].update(mode="realtime", wait_for_scenario=False, stop_after_s=0.0)
    domain = 150 + os.getpid() % 50
    env = {**os.environ, "ROS_DOMAIN_ID": str(domain)}
    procs = [(name, subprocess.Popen(_executable(module, script) + ros_args(params[name]),
                                     env=env, stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL))
             for name, module, script in NODE_PROCESSES]
    rt.init(args=[], domain_id=domain)
    node = rt.create_node("realtime_probe")
    js = rt.message_type(topics.JOINT_STATES.ros_type)
    states: dict[int, float] = {}
    commands: dict[int, float] = {}

    def stamp(msg) -> int:
        return msg.header.stamp.sec * NS + msg.header.stamp.nanosec

    node.create_subscription(js, topics.JOINT_STATES.name,
                             lambda m: states.setdefault(stamp(m), time.monotonic()),
                             topics.JOINT_STATES.qos)
    node.create_subscription(js, topics.EFFORT_COMMANDS.name,
                             lambda m: commands.setdefault(stamp(m), time.monotonic()),
                             topics.EFFORT_COMMANDS.qos)
    executor = rt.Executor()
    executor.add_node(node)
    try:
        executor.spin_until(lambda: len(commands) > 10, 60.0)
        states.clear()
        commands.clear()
        executor.spin_until(lambda: False, duration_s)
        rss = {name: peak_rss_mb(proc.pid) for name, proc in procs}
    finally:
        stop_processes(procs)
        executor.shutdown(5.0)
        rt.shutdown()
    stamps = sorted(states)
    if not commands:
        raise SystemExit(f"no command observed in {duration_s:g} s ({len(states)} states)")
    walls = np.array([states[s] for s in stamps])
    sim = (np.array(stamps) - stamps[0]) / NS
    period = np.diff(walls) - np.diff(sim)
    # Drift: the slope of arrival wall time against sim time (a least-squares line is
    # immune to the jitter of the first and last arrival), over the whole run.
    slope = np.polyfit(sim, walls - walls[0], 1)[0]
    drift_ms = (slope - 1.0) * sim[-1] * 1e3
    expected = int(round(sim[-1] * 100)) + 1
    latency = np.array([commands[s] - states[s] for s in stamps if s in commands]) * 1e6
    print(f"realtime mode, {duration_s:g} s observed from another process (law {law})")
    print(f"  states received {len(stamps)} of {expected} expected -> lost "
          f"{expected - len(stamps)}")
    print(f"  commands answered {len(latency)} of {len(stamps)} states -> lost "
          f"{len(stamps) - len(latency)}")
    print(f"  clock drift (wall - sim, fitted) over {sim[-1]:.0f} s: {drift_ms:+.3f} ms")
    print(f"  period error |arrival interval - 10 ms|: p50 {np.median(np.abs(period)) * 1e6:.0f} us"
          f", p99 {np.percentile(np.abs(period), 99) * 1e6:.0f} us")
    print(f"  state -> command latency: p50 {np.median(latency):.0f} us, "
          f"p99 {np.percentile(latency, 99):.0f} us")
    print("  peak RSS per node (MB): " + ", ".join(f"{k} {v:.0f}" for k, v in rss.items()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("lockstep", "realtime"))
    parser.add_argument("--duration", type=float, default=None)
    parser.add_argument("--repeats", type=int, default=1)
    parser.add_argument("--law", default="proposed")
    args = parser.parse_args()
    if args.what == "lockstep":
        bench_lockstep(args.duration or 40.0, args.repeats, args.law)
    else:
        bench_realtime(args.duration or 60.0, args.law)


if __name__ == "__main__":
    main()
