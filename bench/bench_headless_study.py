"""Headless study speed: simulated time / wall time per controller (median of repeats).

    .venv/bin/python bench/bench_headless_study.py [--repeats 3] [--scenario FILE]

Goal (issue 2): >= 100x real time on a 2-core machine. Prints one row per
controller, plus where the time goes (plant vs law) from one profiled run.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time

from dualarm_controller.experiment import load_setup, run_controller
from dualarm_controller.gains import load_controller_config
from dualarm_sim.study import DivergenceLimits


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default=None)
    parser.add_argument("--controllers", default="proposed,ssmc,ctc")
    parser.add_argument("--profile", action="store_true", help="print the top functions")
    args = parser.parse_args()

    setup = load_setup(args.scenario)
    n_arms, n = len(setup.description.arms), 3
    # A wide divergence band so every law runs the whole timeline and the ratio compares
    # equal work; a lost arm still stops the run early and is flagged below.
    limits = DivergenceLimits(max_abs_error_deg=1e9, max_abs_velocity_rad_s=1e9)
    print(f"{'controller':>10} | {'sim s':>6} | {'wall s (median)':>15} | {'x real time':>11}")
    print(f"{'-' * 10}-|-{'-' * 6}-|-{'-' * 15}-|-{'-' * 11}")
    for law in args.controllers.split(","):
        config = load_controller_config(None, n_arms, n, law=law)
        walls, sim = [], 0.0
        for _ in range(args.repeats):
            started = time.perf_counter()
            log = run_controller(setup, law, config, limits=limits)
            walls.append(time.perf_counter() - started)
            sim = len(log.t_s) / config.rate_hz
        wall = statistics.median(walls)
        note = "" if log.diverged_at_s is None else f"  (stopped at {log.diverged_at_s:.2f} s)"
        print(f"{law:>10} | {sim:6.1f} | {wall:15.3f} | {sim / wall:11.1f}{note}")
    if args.profile:
        config = load_controller_config(None, n_arms, n, law="proposed")
        prof = cProfile.Profile()
        prof.runcall(run_controller, setup, "proposed", config, limits=limits)
        pstats.Stats(prof).sort_stats("tottime").print_stats(12)


if __name__ == "__main__":
    main()
