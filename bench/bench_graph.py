"""Node-graph benchmarks (issue 3): lockstep speed and node memory, realtime timing.

    .venv/bin/python bench/bench_graph.py lockstep [--duration 40] [--repeats 1]
    .venv/bin/python bench/bench_graph.py realtime [--duration 60]
    .venv/bin/python bench/bench_graph.py all [...]            (both, one JSON)
    options: --law proposed, --json PATH (write the numbers there as well)

lockstep: the study over rclpy/DDS as `dualarm study` runs it (run_multi_process: each
node in its own process, collector and recorder in the study's process, a bag
written), beside the same study with every node in one process (run_in_process, also
recorded). Each run gets a fresh process of its own (a failed run is tried again, up
to 3 times, and reported). Realtime factor = simulated s / wall s, in the loop (wall
from the first state to the last sample, start-up excluded, as `realtime_factor` in
metrics.json) and for the whole call (start-up and shutdown included, as
`wall_time_s` there); medians over --repeats.
Peak RSS (VmHWM) of each node process at the end of its run (goal <= 130 MB), of the
study's process (collector + recorder) and of the all-in-one process.
realtime: the simulator's 100 Hz wall-clock loop with scenario and controller nodes,
each in its own process, observed from this one with the DDS timestamps of every
sample: clock drift (line fitted to /clock stamp vs arrival), period error p50/p99,
state -> command latency p50/p99, states and commands lost.
All traffic stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) on a
private domain (claimed from dualarm_msgs_util.domains.BENCH_DOMAINS).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import yaml

from dualarm_msgs_util import topics
from dualarm_msgs_util.config import resolve_path
from dualarm_msgs_util.dds import localhost_discovery
from dualarm_msgs_util.domains import BENCH_DOMAINS, claim_domain_id
from dualarm_msgs_util.errors import GraphError
from dualarm_msgs_util.node_main import spin_until
from dualarm_msgs_util.stamps import NS_PER_S as NS
from dualarm_study.graph_collector import GraphStudyError
from dualarm_study.graph_study import lockstep_parameters, run_in_process, run_multi_process
from dualarm_study.node_processes import NODE_PROCESSES, spawn_nodes, stop_processes
from dualarm_study.spec import load_spec

RSS_GOAL_MB = 130.0
#: Tries per lockstep run (a run whose graph stalls or never comes up is run again).
STUDY_ATTEMPTS = 3
#: Wall s to wait for the realtime graph's first answered states.
RT_STARTUP_S = 60.0
#: After the realtime window: keep listening this long for commands answering its states.
RT_GRACE_S = 0.5


# ------------------------------------------------------------------ helpers


def private_domain() -> int:
    """A free id of the benchmarks' range (dualarm_msgs_util.domains), held until exit."""
    try:
        return claim_domain_id(BENCH_DOMAINS)[0]
    except GraphError as exc:  # no free id of the range
        raise SystemExit(str(exc)) from None


def status_mb(pid: int | str, field: str) -> float | None:
    """A memory field of /proc/<pid>/status (VmHWM, VmRSS) in MB; None once it has gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(f"{field}:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def peak_rss_mb(pid: int | str = "self") -> float | None:
    """VmHWM of a process in MB (None once it has gone)."""
    return status_mb(pid, "VmHWM")


def _node_name(argv: list[str]) -> str | None:
    """Which of the graph's node processes a command line starts."""
    for name, module, script in NODE_PROCESSES:
        if module in argv or any(Path(a).name == script for a in argv[:2]):
            return name
    return None


def node_children() -> dict[str, int]:
    """{node name: pid} of this process's node children (scanning /proc: no psutil, and
    /proc/<pid>/task/*/children is not on every kernel)."""
    me = os.getpid()
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            ppid = int(stat.rsplit(")", 1)[1].split()[1])
            if ppid != me:
                continue
            argv = Path(f"/proc/{entry}/cmdline").read_bytes().decode().split("\0")
        except (OSError, ValueError, IndexError):
            continue
        name = _node_name(argv)
        if name is not None:
            found[name] = int(entry)
    return found


class RssProbe:
    """The study's progress callback: reads the node processes' VmHWM at each call (the
    last comes after the loop, before the nodes are stopped)."""

    def __init__(self) -> None:
        self.pids: dict[str, int] = {}
        self.rss: dict[str, float] = {}

    def __call__(self, sim_s: float) -> None:
        if len(self.pids) < len(NODE_PROCESSES):
            self.pids = node_children()
        for name, pid in self.pids.items():
            mb = peak_rss_mb(pid)
            if mb is not None:
                self.rss[name] = max(mb, self.rss.get(name, 0.0))


def short_scenario(duration_s: float, folder: Path) -> str:
    """config/study_paper.yaml cut to `duration_s`: phases that would start later are
    dropped, the last one kept is cut at the end."""
    doc = yaml.safe_load(resolve_path("config/study_paper.yaml").read_text())
    params = doc["/**"]["ros__parameters"]["scenario"]
    params["duration_s"] = float(duration_s)
    phases = params.get("phases") or {}
    for name in list(phases):
        if phases[name]["t_start_s"] >= duration_s:
            del phases[name]
        else:
            phases[name]["t_end_s"] = min(phases[name]["t_end_s"], float(duration_s))
    out = folder / "scenario.yaml"
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return str(out.resolve())


def _median(values: list) -> float | None:
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


# ------------------------------------------------------------------ lockstep


def _study_in_this_process(kind: str, law: str, scenario: str | None, domain: int,
                           bag: str | None) -> dict:
    """One lockstep study (`kind` multi | in), run in a fresh process (see run_study)."""
    localhost_discovery()
    multi = kind == "multi"
    spec = load_spec(scenario)
    probe = RssProbe() if multi else None
    started = time.perf_counter()
    collector = (run_multi_process if multi else run_in_process)(
        spec, law, domain, probe, bag_dir=Path(bag) if bag else None)
    wall = time.perf_counter() - started
    sim = len(collector.assembler.complete_stamps()) / spec.rate_hz
    # The loop as metrics.json's realtime_factor counts it: first state to last sample.
    loop_s = collector.last_progress_wall - collector.first_state_wall
    row = {"sim_s": sim, "wall_s": wall, "factor_total": sim / wall,
           "factor_loop": sim / loop_s if loop_s else None, "loop_wall_s": loop_s,
           "diverged_at_s": collector.assembler.diverged_at_s, "main_rss_mb": peak_rss_mb(),
           "bag_mb": None, "bag_messages": None}
    if bag:
        from dualarm_msgs_util.bag import read_bag

        row["bag_mb"] = sum(p.stat().st_size for p in Path(bag).rglob("*")
                            if p.is_file()) / 2**20
        row["bag_messages"] = len(read_bag(bag).messages)
        shutil.rmtree(bag, ignore_errors=True)
    if probe is not None:
        row["node_rss_mb"] = dict(probe.rss)
    return row


def run_study(kind: str, law: str, scenario: str | None, domain: int, bag: Path | None,
              attempts: int = STUDY_ATTEMPTS) -> dict:
    """A study in a fresh process of its own, as `dualarm study` runs one: the process's
    VmHWM is that run's alone, and no rclpy context of an earlier run lives on in it (a
    second run_multi_process in one process lost the controller's topics, or all of them,
    in about half the runs). A run that fails (GraphStudyError: the graph stalled or never
    came up) is tried again, up to `attempts` in all; the failures are in the row."""
    failures: list[str] = []
    spawn = multiprocessing.get_context("spawn")
    for _ in range(attempts):
        if bag is not None:
            shutil.rmtree(bag, ignore_errors=True)
        with ProcessPoolExecutor(1, mp_context=spawn) as pool:
            try:
                row = pool.submit(_study_in_this_process, kind, law, scenario, domain,
                                  str(bag) if bag is not None else None).result()
            except GraphStudyError as exc:
                failures.append(str(exc))
                print(f"  ({kind} run failed, trying again: {exc})", flush=True)
                continue
        row["failed_attempts"] = failures
        return row
    raise SystemExit(f"{kind}-process study failed {attempts} times; last: {failures[-1]}")


def bench_lockstep(duration_s: float, repeats: int, law: str, domain: int) -> dict:
    folder = Path(tempfile.mkdtemp(prefix="bench_graph_"))
    try:
        scenario = (short_scenario(duration_s, folder) if duration_s != 40.0 else None)
        runs: dict[str, list[dict]] = {"multi_process": [], "in_process": []}
        for k in range(repeats):  # alternated, so a busy spell of the machine hits both
            for label, kind in (("multi_process", "multi"), ("in_process", "in")):
                runs[label].append(run_study(kind, law, scenario, domain,
                                             folder / f"{kind}_{k}"))
                print(f"  {kind}-process run {k + 1}/{repeats}: "
                      f"{_fmt(runs[label][-1]['factor_loop'], '.1f')}x in the loop", flush=True)
    finally:
        shutil.rmtree(folder, ignore_errors=True)
    result: dict = {"law": law, "duration_s": duration_s, "repeats": repeats,
                    "rss_goal_mb": RSS_GOAL_MB}
    for label, rows in runs.items():
        result[label] = {
            "sim_s": _median([r["sim_s"] for r in rows]),
            "wall_s": _median([r["wall_s"] for r in rows]),
            "realtime_factor_loop": _median([r["factor_loop"] for r in rows]),
            "realtime_factor_total": _median([r["factor_total"] for r in rows]),
            "bag_mb": _median([r["bag_mb"] for r in rows]),
            "bag_messages": rows[-1]["bag_messages"],
            "main_process_rss_mb": max(r["main_rss_mb"] or 0.0 for r in rows),
            "diverged_at_s": rows[-1]["diverged_at_s"],
            "failed_attempts": sum(len(r["failed_attempts"]) for r in rows),
            "runs": rows,
        }
    rss: dict[str, float] = {}
    for row in runs["multi_process"]:
        for name, mb in row["node_rss_mb"].items():
            rss[name] = max(mb, rss.get(name, 0.0))
    result["multi_process"]["node_rss_mb"] = rss
    result["rss_within_goal"] = bool(rss) and all(v <= RSS_GOAL_MB for v in rss.values())
    print_lockstep(result)
    return result


def print_lockstep(r: dict) -> None:
    print(f"\nlockstep study over DDS, law {r['law']}, {r['duration_s']:g} s scenario, "
          f"median of {r['repeats']}, recorder on")
    print(f"{'graph':>24} | {'sim s':>6} | {'wall s':>7} | {'x rt loop':>9} | "
          f"{'x rt total':>10} | {'bag MB':>6}")
    print(f"{'-' * 24}-|-{'-' * 6}-|-{'-' * 7}-|-{'-' * 9}-|-{'-' * 10}-|-{'-' * 6}")
    for key, label in (("multi_process", "one process per node"),
                       ("in_process", "all nodes in one process")):
        m = r[key]
        print(f"{label:>24} | {m['sim_s']:6.1f} | {m['wall_s']:7.2f} | "
              f"{_fmt(m['realtime_factor_loop'], '9.1f')} | "
              f"{m['realtime_factor_total']:10.1f} | {m['bag_mb']:6.1f}")
    rss = r["multi_process"]["node_rss_mb"]
    over = [k for k, v in rss.items() if v > RSS_GOAL_MB]
    print("peak RSS (VmHWM, MB): " + ", ".join(f"{k} {v:.0f}" for k, v in rss.items())
          + f" (goal <= {RSS_GOAL_MB:g} each: "
          + (f"{', '.join(over)} over" if over else "met") + "); "
          f"study process (collector + recorder) {r['multi_process']['main_process_rss_mb']:.0f}"
          f"; all nodes in one process {r['in_process']['main_process_rss_mb']:.0f}")
    failed = {k: r[k]["failed_attempts"] for k in ("multi_process", "in_process")}
    if any(failed.values()):
        print(f"failed attempts (retried): {failed}")


# ------------------------------------------------------------------ realtime


def bench_realtime(duration_s: float, law: str, domain: int) -> dict:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    params = lockstep_parameters(load_spec(), law)
    params["simulator"].update(mode="realtime", wait_for_scenario=False, stop_after_s=0.0)
    # Realtime holds the latest command: the controller answers from the first state (its
    # default), not once lockstep's readers (this probe has no internals reader) matched.
    params["controller"]["min_command_subscribers"] = 0
    rate_hz = float(params["/**"]["rate_hz"])
    log_dir = Path(tempfile.mkdtemp(prefix="bench_graph_rt_"))
    procs = spawn_nodes(params, domain, log_dir)
    rclpy.init(args=[], domain_id=domain)
    node = Node("realtime_probe")
    # stamp (ns) -> (source timestamp, reception timestamp), both DDS's (system clock, ns)
    clock: dict[int, tuple[int, int]] = {}
    states: dict[int, tuple[int, int]] = {}
    commands: dict[int, tuple[int, int]] = {}
    window = {"open": True}

    def stamp_of(t) -> int:
        return t.sec * NS + t.nanosec

    def keep(table: dict, stamp: int, info: dict, always: bool = False) -> None:
        if window["open"] or always:
            table.setdefault(stamp, (info["source_timestamp"], info["received_timestamp"]))

    node.create_subscription(topics.message_class(topics.CLOCK.ros_type), topics.CLOCK.name,
                             lambda m, i: keep(clock, stamp_of(m.clock), i), topics.CLOCK.qos)
    js = topics.message_class(topics.JOINT_STATES.ros_type)
    node.create_subscription(js, topics.JOINT_STATES.name,
                             lambda m, i: keep(states, stamp_of(m.header.stamp), i),
                             topics.JOINT_STATES.qos)
    node.create_subscription(js, topics.EFFORT_COMMANDS.name,
                             lambda m, i: keep(commands, stamp_of(m.header.stamp), i, True),
                             topics.EFFORT_COMMANDS.qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)

    def died() -> str | None:
        for name, proc in procs:
            if proc.poll() is not None:
                tail = (log_dir / f"{name}.log").read_text().strip().splitlines()[-5:]
                return f"the {name} node exited with status {proc.returncode}: " + \
                    " | ".join(tail)
        return None

    rss: dict[str, float | None] = {}
    try:
        if not spin_until(executor, lambda: len(commands) > 10 or died() is not None,
                          RT_STARTUP_S) or died():
            raise SystemExit(f"realtime graph not answering within {RT_STARTUP_S:g} s: "
                             f"{died() or f'{len(states)} states, {len(commands)} commands'}")
        for table in (clock, states, commands):
            table.clear()
        started = time.monotonic()
        spin_until(executor, lambda: died() is not None, duration_s)
        window["open"] = False
        observed = time.monotonic() - started
        spin_until(executor, lambda: False, RT_GRACE_S)
        if died():
            raise SystemExit(died())
        rss = {name: peak_rss_mb(proc.pid) for name, proc in procs}
    finally:
        stop_processes(procs)
        executor.shutdown(5.0)
        node.destroy_node()
        rclpy.try_shutdown()
        shutil.rmtree(log_dir, ignore_errors=True)
    result = realtime_metrics(clock, states, commands, rate_hz)
    result.update(law=law, duration_s=duration_s, observed_wall_s=observed,
                  node_rss_mb=rss, main_process_rss_mb=peak_rss_mb())
    print_realtime(result)
    return result


def realtime_metrics(clock: dict, states: dict, commands: dict, rate_hz: float) -> dict:
    period_ns = int(round(NS / rate_hz))
    if len(clock) < 3 or not states:
        raise SystemExit(f"too little observed: {len(clock)} clock, {len(states)} states")
    stamps = np.array(sorted(clock), dtype=np.int64)
    sim = (stamps - stamps[0]) / NS
    arrival = np.array([clock[s][1] for s in stamps], dtype=np.int64)
    wall = (arrival - arrival[0]) / NS
    # Drift: slope of arrival wall time against sim time, a least-squares line (immune to
    # the jitter of the first and last arrival), extrapolated over the whole window.
    slope = float(np.polyfit(sim, wall, 1)[0])
    span = float(sim[-1])
    consecutive = np.diff(stamps) == period_ns
    period_err = np.abs(np.diff(wall) - np.diff(sim))[consecutive] * 1e6
    st = np.array(sorted(states), dtype=np.int64)
    expected_states = int(round((st[-1] - st[0]) / period_ns)) + 1
    # state published (its source timestamp) -> command received here (a stand-in for
    # the simulator, which takes it over the same localhost transport)
    latency = np.array([commands[s][1] - states[s][0] for s in st if s in commands]) / 1e3
    if latency.size == 0:
        raise SystemExit(f"no command answered any of {len(st)} states")
    return {
        "rate_hz": rate_hz,
        "sim_span_s": span,
        "clock_samples": int(stamps.size),
        "clock_lost": int(round((stamps[-1] - stamps[0]) / period_ns)) + 1 - int(stamps.size),
        "clock_drift_ms": (slope - 1.0) * span * 1e3,
        "clock_drift_ppm": (slope - 1.0) * 1e6,
        "clock_offset_end_ms": float(wall[-1] - sim[-1]) * 1e3,
        "period_error_us": {"p50": float(np.median(period_err)),
                            "p99": float(np.percentile(period_err, 99)),
                            "max": float(period_err.max())},
        "states_received": int(st.size),
        "states_expected": expected_states,
        "states_lost": expected_states - int(st.size),
        "commands_answered": int(latency.size),
        "commands_lost": int(st.size - latency.size),
        "latency_us": {"p50": float(np.median(latency)),
                       "p99": float(np.percentile(latency, 99)),
                       "max": float(latency.max())},
    }


def print_realtime(r: dict) -> None:
    pe, lat = r["period_error_us"], r["latency_us"]
    print(f"\nrealtime mode at {r['rate_hz']:g} Hz, law {r['law']}: "
          f"{r['observed_wall_s']:.1f} s observed from another process")
    print(f"{'measure':>34} | value")
    print(f"{'-' * 34}-|-{'-' * 30}")
    rows = [
        ("clock drift (fitted, wall - sim)", f"{r['clock_drift_ms']:+.3f} ms over "
         f"{r['sim_span_s']:.0f} s ({r['clock_drift_ppm']:+.1f} ppm)"),
        ("period error |interval - 10 ms|", f"p50 {pe['p50']:.0f} us, p99 {pe['p99']:.0f} us"
         f" (max {pe['max']:.0f})"),
        ("state -> command latency", f"p50 {lat['p50']:.0f} us, p99 {lat['p99']:.0f} us"
         f" (max {lat['max']:.0f})"),
        ("states lost", f"{r['states_lost']} of {r['states_expected']}"),
        ("/clock samples lost", f"{r['clock_lost']} of {r['clock_samples'] + r['clock_lost']}"),
        ("commands lost (states unanswered)", f"{r['commands_lost']} of {r['states_received']}"),
        ("peak RSS (MB)", ", ".join(f"{k} {_fmt(v, '.0f')}" for k, v in r["node_rss_mb"].items())
         + f"; probe {_fmt(r['main_process_rss_mb'], '.0f')}"),
    ]
    for label, value in rows:
        print(f"{label:>34} | {value}")


# ------------------------------------------------------------------ main


def _meta(domain: int) -> dict:
    import rclpy

    return {"python": platform.python_version(), "cpus": os.cpu_count(),
            "load_avg": os.getloadavg(), "domain_id": domain,
            "rmw": rclpy.get_rmw_implementation_identifier(),
            "discovery_range": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"),
            "argv": sys.argv[1:], "when": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("lockstep", "realtime", "all"))
    parser.add_argument("--duration", type=float, default=None,
                        help="lockstep: scenario length (s, default 40); realtime: "
                             "observation window (s, default 60)")
    parser.add_argument("--repeats", type=int, default=1, help="lockstep runs per graph")
    parser.add_argument("--law", default="proposed")
    parser.add_argument("--json", type=Path, default=None, help="also write the numbers here")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    localhost_discovery()
    domain = private_domain()
    os.environ["ROS_DOMAIN_ID"] = str(domain)  # node processes and rclpy alike
    out: dict = {"meta": _meta(domain)}
    if args.what in ("lockstep", "all"):
        out["lockstep"] = bench_lockstep(args.duration or 40.0, args.repeats, args.law, domain)
    if args.what in ("realtime", "all"):
        out["realtime"] = bench_realtime(args.duration or 60.0, args.law, domain)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
        print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
