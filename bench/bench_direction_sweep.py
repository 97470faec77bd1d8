"""Randomised sweep of actuator-direction faults (dualarm_study.sweep), timed.

Prints one row per law and direction mode: cases passed, diverged, false switches,
worst recovery and peak, longest saturation, wall time. The cases are
config/sweep.yaml's (what `dualarm sweep` runs); docs/direction-faults.md reads them.

With --against REV it first runs the sweep of another commit (its whole package
tree, unpacked with `git archive` into a temporary folder) on the same cases, proposed
law, robust mode, and prints both wall times and whether the numbers agree: the
before/after of issue 13's goal (200 cases on 2 cores in <= 30 s).

    .venv/bin/python bench/bench_direction_sweep.py [--cases 200] [--seed 7] [--jobs 2]
        [--laws proposed] [--modes robust,paper] [--against 4887286] [--verbose]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dualarm_study.sweep.cases import draw_cases
from dualarm_study.sweep.config import load_sweep_config
from dualarm_study.sweep.engines import check_laws, run_sweep
from dualarm_study.sweep.scoring import longest_saturation, summary

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("dualarm_msgs_util", "dualarm_sim", "dualarm_controller", "dualarm_study")

#: Run in the other commit's tree: its sweep package if it has one (split by concern), else
#: its sweep module (dualarm_study's, or dualarm_controller's before the studies had their
#: own package), else its bench script (before issue 13 the sweep lived only there).
#: Prints the robust summary as JSON.
OLD_SWEEP = r"""
import importlib.util, json, os, sys, time, types
import numpy as np
import dualarm_sim
assert dualarm_sim.__file__.startswith(os.getcwd()), dualarm_sim.__file__
n, seed, jobs = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
s = None
if os.path.isdir("ros2_ws/src/dualarm_study/dualarm_study/sweep"):
    from dualarm_study.sweep import cases, config, engines, scoring
    s = types.SimpleNamespace(load_sweep_config=config.load_sweep_config,
                              draw_cases=cases.draw_cases, run_sweep=engines.run_sweep,
                              summary=scoring.summary,
                              longest_saturation=scoring.longest_saturation)
elif os.path.exists("ros2_ws/src/dualarm_study/dualarm_study/sweep.py"):
    from dualarm_study import sweep as s
elif os.path.exists("ros2_ws/src/dualarm_controller/dualarm_controller/sweep.py"):
    from dualarm_controller import sweep as s
if s is not None:
    config = s.load_sweep_config()
    cases = s.draw_cases(n, seed, config)
    started = time.perf_counter()
    results = s.run_sweep(cases, ["proposed"], config, "robust", jobs)["proposed"]["results"]
    wall = time.perf_counter() - started
    out = s.summary(results, wall)
    out["longest_saturation_s"] = s.longest_saturation(results)
else:
    spec = importlib.util.spec_from_file_location("bench_direction_sweep",
                                                  "bench/bench_direction_sweep.py")
    b = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = b
    spec.loader.exec_module(b)
    rng = np.random.default_rng(seed)
    cases = [b.make_case(rng, i) for i in range(n)]
    started = time.perf_counter()
    out = b.summary(b.sweep(cases, "robust", jobs))
    out["wall_time_s"] = time.perf_counter() - started
    out = {k: (None if v == float("inf") else v) for k, v in out.items()}
print(json.dumps(out))
"""


def run_other_commit(rev: str, cases: int, seed: int, jobs: int) -> dict:
    """The sweep of commit `rev` in a subprocess over that commit's own packages."""
    with tempfile.TemporaryDirectory(prefix="sweep-rev-") as tmp:
        archive = subprocess.run(["git", "-C", str(REPO), "archive", rev], check=True,
                                 capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        env = dict(os.environ, DUALARM_SHARE=tmp,
                   PYTHONPATH=os.pathsep.join(str(Path(tmp, "ros2_ws", "src", p))
                                              for p in PACKAGES))
        proc = subprocess.run([sys.executable, "-c", OLD_SWEEP, str(cases), str(seed),
                               str(jobs)], cwd=tmp, env=env, capture_output=True, text=True,
                              check=False)
        if proc.returncode != 0:
            raise SystemExit(f"the sweep of {rev} failed:\n{proc.stderr[-3000:]}")
        return json.loads(proc.stdout.strip().splitlines()[-1])


def _fmt(x: float | None, digits: int) -> str:
    return "never" if x is None else f"{x:.{digits}f}"


def row(label: str, s: dict) -> str:
    return (f"| {label} | {s['cases']} | {s['passed']} | {s['diverged']} | "
            f"{s['false_switches']} | {_fmt(s['worst_recovery_s'], 2)} | "
            f"{_fmt(s['worst_peak_deg'], 1)} | {s['longest_saturation_s']:.2f} | "
            f"{s['wall_time_s']:.1f} |")


def print_failures(results: list[dict]) -> None:
    for r in results:
        if not r["passed"]:
            c = r["case"]
            print("  FAIL", c.index, c.kind, dict(c.first_direction_gains),
                  dict(c.second_direction_gains), c.mass_scales,
                  c.tool_force and round(c.force_magnitude_n, 1),
                  [(ev["recovery_s"], ev["peak_deg"] and round(ev["peak_deg"], 2))
                   for ev in r["events"]], r["saturation_max_s"], r["false_switches"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=200)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--laws", default="proposed")
    parser.add_argument("--modes", default="robust,paper")
    parser.add_argument("--against", metavar="REV",
                        help="first time this commit's sweep on the same cases")
    parser.add_argument("--verbose", action="store_true", help="print every failing case")
    args = parser.parse_args()
    config = load_sweep_config()
    cases = draw_cases(args.cases, args.seed, config)
    laws = check_laws(args.laws.split(","))
    print(f"{args.cases} cases, seed {args.seed}, {config.duration_s:g} s each, "
          f"{args.jobs} jobs, controller 100 Hz")
    header = ("| run | cases | passed | diverged | false switches | worst recovery (s) "
              "| worst peak (deg) | longest saturation (s) | wall (s) |\n"
              "|---|---|---|---|---|---|---|---|---|")
    before = None
    if args.against:
        before = run_other_commit(args.against, args.cases, args.seed, args.jobs)
        print(header)
        print(row(f"{args.against} proposed robust", before))
    else:
        print(header)
    for mode in args.modes.split(","):
        for law in laws:
            started = time.perf_counter()
            results = run_sweep(cases, [law], config, mode, args.jobs)[law]["results"]
            s = summary(results, time.perf_counter() - started)
            s["longest_saturation_s"] = longest_saturation(results)
            print(row(f"{law} {mode}", s), flush=True)
            if before is not None and law == "proposed" and mode == "robust":
                differ = {k: (before[k], s[k]) for k in s
                          if k != "wall_time_s" and before[k] != s[k]}
                print(f"\nwall time {before['wall_time_s']:.1f} s -> {s['wall_time_s']:.1f} s "
                      f"({before['wall_time_s'] / s['wall_time_s']:.2f}x); numbers "
                      + (f"identical to {args.against}'s" if not differ else
                         f"differ from {args.against}'s (before, now): {differ}") + "\n")
            if args.verbose:
                print_failures(results)


if __name__ == "__main__":
    main()
