"""Headless study speed: simulated time / wall time per controller (median of repeats).

    .venv/bin/python bench/bench_headless_study.py [--repeats 3] [--scenario FILE]
    .venv/bin/python bench/bench_headless_study.py --baseline HEAD~3   # before/after

Goal (issue 13): >= 100x real time per controller on one core. Prints one row per
controller: the real-time factor and, from a second run with timers around the two
calls, the mean per control period of the plant's step, of the law's compute and of the
rest of the loop. With `--baseline REF` the same is measured for the code of git
revision REF (exported to a temporary folder, run in its own processes), alternating
with the working tree in one run, so both see the same machine load; `--profile` prints
the top functions of one proposed run.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("dualarm_msgs_util", "dualarm_sim", "dualarm_controller", "dualarm_study")
#: What a baseline needs besides the packages: configuration and robot descriptions.
TREE_PARTS = ("ros2_ws", "config", "urdf")


def measure(law: str, scenario: str | None) -> dict:
    """One untimed run (real-time factor) and one with timers (per-period split). Built
    from the layers every tree has (description, timeline, gains, closed loop), so a
    baseline from before dualarm_study.spec runs it too."""
    from dualarm_controller.gains import load_controller_config
    from dualarm_controller.laws import make_law
    from dualarm_description.model import build_model, load_description
    from dualarm_msgs_util.config import DEFAULT_SCENARIO_FILE
    from dualarm_sim.plant import MultiArmPlant
    from dualarm_sim.scenario import load_timeline

    closed_loop = _closed_loop()
    description = load_description()
    nominal = build_model(description)
    timeline = load_timeline(scenario or DEFAULT_SCENARIO_FILE, nominal.joint_names,
                             description.arm_names)
    config = load_controller_config(None, nominal.n_arms, nominal.n_joints, law=law)
    # A wide divergence band so every law runs the whole timeline and the ratio compares
    # equal work; a lost arm still stops the run early and is flagged.
    limits = closed_loop.DivergenceLimits(max_abs_error_deg=1e9, max_abs_velocity_rad_s=1e9)

    def run(timed: bool):
        plant = MultiArmPlant(build_model(description, plant=True))
        control = make_law(law, nominal, config.gains, config.dt_s)
        if timed:
            _time_calls(plant, "step", spent, "plant")
            _time_calls(control, "compute", spent, "law")
        started = time.perf_counter()
        log = closed_loop.run_study(plant, control, timeline, config.rate_hz, limits)
        return log, time.perf_counter() - started

    spent = {"plant": 0.0, "law": 0.0}
    log, wall = run(timed=False)
    periods = len(log.t_s)
    _, timed_wall = run(timed=True)
    per_period_us = {k: 1e6 * v / periods for k, v in spent.items()}
    per_period_us["rest"] = 1e6 * timed_wall / periods - sum(per_period_us.values())
    return {"realtime": periods / config.rate_hz / wall, "per_period_us": per_period_us,
            "stopped_at_s": log.diverged_at_s}


def _closed_loop():
    """The closed-loop module of the tree in the working directory: dualarm_study's, or
    that of a baseline from before that package existed (dualarm_sim.study)."""
    import importlib

    if Path("ros2_ws/src/dualarm_study").is_dir():
        return importlib.import_module("dualarm_study.closed_loop")
    return importlib.import_module("dualarm_sim.study")


def _time_calls(obj: object, method: str, spent: dict, key: str) -> None:
    """Replace obj.method by a wrapper that adds its wall time to spent[key]."""
    inner = getattr(obj, method)

    def timed(*args, **kwargs):
        started = time.perf_counter()
        try:
            return inner(*args, **kwargs)
        finally:
            spent[key] += time.perf_counter() - started

    setattr(obj, method, timed)


def export_tree(rev: str, folder: Path) -> Path:
    """The packages, config and URDFs of git revision `rev`, in `folder`."""
    archive = subprocess.run(["git", "-C", str(REPO), "archive", rev, *TREE_PARTS],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(folder)], input=archive, check=True)
    return folder


def worker_env(tree: Path) -> dict[str, str]:
    """The environment of a process that imports the packages of `tree` first."""
    env = dict(os.environ)
    paths = [str(tree / "ros2_ws" / "src" / p) for p in PACKAGES]
    env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")])
    return env


def run_in_tree(script: str, tree: Path, args: list[str]) -> dict:
    """`script --worker ARGS` in a fresh process that imports the packages of `tree`; its
    last stdout line is its JSON result, whose `imported_from` must lie in `tree`."""
    cmd = [sys.executable, script, "--worker", *args]
    out = subprocess.run(cmd, cwd=tree, env=worker_env(tree), check=True, capture_output=True,
                         text=True)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    if not result["imported_from"].startswith(str(tree)):
        raise RuntimeError(f"worker imported {result['imported_from']}, not {tree}")
    return result


def run_worker(tree: Path, law: str, scenario: str | None) -> dict:
    """`measure` in a fresh process that imports the packages of `tree`."""
    return run_in_tree(__file__, tree,
                       [law, *(["--scenario", str(Path(scenario).resolve())] if scenario else [])])


def summarise(results: list[dict]) -> dict:
    """Medians over repeats."""
    split = {k: statistics.median(r["per_period_us"][k] for r in results)
             for k in ("plant", "law", "rest")}
    return {"realtime": statistics.median(r["realtime"] for r in results), "us": split,
            "stopped_at_s": results[-1]["stopped_at_s"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default=None)
    parser.add_argument("--controllers", default="proposed,ssmc,ctc")
    parser.add_argument("--baseline", default=None, metavar="REF",
                        help="git revision to compare with, measured in the same run")
    parser.add_argument("--profile", action="store_true", help="print the top functions")
    parser.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        import dualarm_sim

        result = measure(args.worker, args.scenario)
        result["imported_from"] = dualarm_sim.__file__
        print(json.dumps(result))
        return

    laws = args.controllers.split(",")
    with tempfile.TemporaryDirectory(prefix="bench_headless_") as tmp:
        trees = {"after": REPO}
        if args.baseline:
            trees = {"before": export_tree(args.baseline, Path(tmp)), **trees}
        runs: dict[tuple[str, str], list[dict]] = {}
        for _ in range(args.repeats):  # alternate the trees: both see the same load
            for law in laws:
                for label, tree in trees.items():
                    runs.setdefault((label, law), []).append(
                        run_worker(tree, law, args.scenario))
    print(f"median of {args.repeats}; us = mean per 10 ms control period"
          + (f"; before = {args.baseline}, after = working tree" if args.baseline else ""))
    header = (f"{'controller':>10} | {'tree':>6} | {'x real time':>11} | {'plant us':>8} | "
              f"{'law us':>7} | {'rest us':>7}")
    print(header)
    print("-" * len(header))
    for law in laws:
        for label in trees:
            s = summarise(runs[(label, law)])
            note = ("" if s["stopped_at_s"] is None
                    else f"  (stopped at {s['stopped_at_s']:.2f} s)")
            print(f"{law:>10} | {label:>6} | {s['realtime']:11.1f} | {s['us']['plant']:8.1f} | "
                  f"{s['us']['law']:7.1f} | {s['us']['rest']:7.1f}{note}")
        if args.baseline:
            before = summarise(runs[("before", law)])["realtime"]
            after = summarise(runs[("after", law)])["realtime"]
            print(f"{law:>10} | {'ratio':>6} | {after / before:10.2f}x |")
    if args.profile:
        from dualarm_study.experiment import HeadlessRunner
        from dualarm_study.spec import load_spec

        spec = load_spec(args.scenario)
        prof = cProfile.Profile()
        prof.runcall(HeadlessRunner().run, spec, "proposed")
        pstats.Stats(prof).sort_stats("tottime").print_stats(15)


if __name__ == "__main__":
    main()
