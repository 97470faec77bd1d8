"""`dualarm sweep`: randomised direction-fault studies (sweep/), local or on a cluster.

    dualarm sweep [--cases N] [--seed S] [--laws proposed,ssmc] [--jobs J]
                  [--config FILE] [--out DIR] [--cluster ADDRESS]
    dualarm sweep --case K [--out FILE]      # case K as a scenario file for `dualarm study`
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import TextIO

DEFAULT_CASES = 200
DEFAULT_SEED = 7
#: Width of the progress bar on a terminal (characters).
BAR_WIDTH = 30
#: Without a terminal (a log file), one progress line per this share of the cases.
LOG_STEP_PERCENT = 10.0


def register(sub: argparse._SubParsersAction) -> None:
    sweep = sub.add_parser("sweep", help="randomised direction-fault cases, headless, in "
                                         "parallel or on a Dask cluster")
    sweep.add_argument("--cases", type=int, default=DEFAULT_CASES,
                       help=f"how many cases (default {DEFAULT_CASES})")
    sweep.add_argument("--seed", type=int, default=DEFAULT_SEED,
                       help=f"random seed: the same seed draws the same cases "
                            f"(default {DEFAULT_SEED})")
    sweep.add_argument("--laws", default="proposed,ssmc",
                       help="comma-separated laws (proposed, ssmc, ssmc_tde, ctc); default "
                            "proposed,ssmc")
    sweep.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                       help="worker processes (default: one per core)")
    sweep.add_argument("--config", help="sweep ranges (default config/sweep.yaml)")
    sweep.add_argument("--out", help="output folder (default runs/sweep-<timestamp>); with "
                                     "--case the scenario file (default sweep_case<K>.yaml)")
    sweep.add_argument("--case", type=int, default=None, metavar="K",
                       help="write case K as a scenario file instead of running the sweep")
    sweep.add_argument("--cluster", default=None, metavar="ADDRESS",
                       help="run the cases on this Dask scheduler (tcp://host:port) "
                            "instead of local processes")
    sweep.set_defaults(func=_cmd_sweep)


def progress_bar(stream: TextIO = sys.stderr):
    """Cases done per law: a bar redrawn in place on a terminal, else a line per 10 %."""
    started = {"law": None, "t": 0.0, "logged": -1.0}
    interactive = stream.isatty()

    def show(law: str, done: int, total: int) -> None:
        if started["law"] != law:
            started.update(law=law, t=time.perf_counter(), logged=-1.0)
        pct = 100.0 * done / total
        wall = time.perf_counter() - started["t"]
        if interactive:
            filled = int(BAR_WIDTH * done / total)
            stream.write(f"\r  {law:>10} [{'#' * filled}{'-' * (BAR_WIDTH - filled)}] "
                         f"{done}/{total} cases  {wall:5.1f} s")
            if done == total:
                stream.write("\n")
        elif pct >= started["logged"] + LOG_STEP_PERCENT or done == total:
            started["logged"] = pct
            stream.write(f"  {law}: {done}/{total} cases ({pct:.0f} %), {wall:.1f} s\n")
        stream.flush()

    return show


def _cmd_sweep(args: argparse.Namespace) -> int:
    from dualarm_msgs_util.errors import ConfigError

    from .sweep.command import case_to_file, sweep_to_folder
    from .sweep.engines import check_laws

    if args.cases < 1:
        raise ConfigError("--cases", "", f"must be at least 1, got {args.cases}")
    if args.seed < 0:
        raise ConfigError("--seed", "", f"must be >= 0, got {args.seed}")
    if args.jobs < 1:
        raise ConfigError("--jobs", "", f"must be at least 1, got {args.jobs}")
    if args.case is not None:
        path = case_to_file(args.case, args.cases, args.seed,
                            args.out or f"sweep_case{args.case}.yaml", args.config)
        print(f"case {args.case} (seed {args.seed}) -> {path}\n"
              f"rerun: dualarm study --scenario {path} [--headless]")
        return 0
    laws = check_laws(x.strip() for x in args.laws.split(",") if x.strip())
    out = args.out or f"runs/sweep-{time.strftime('%Y%m%d-%H%M%S')}"
    where = f"on {args.cluster}" if args.cluster else f"{args.jobs} job(s)"
    print(f"dualarm sweep: {args.cases} cases x {', '.join(laws)}, seed {args.seed}, "
          f"{where} -> {out}", file=sys.stderr)
    result = sweep_to_folder(args.cases, args.seed, laws, out, args.config, args.jobs,
                             args.cluster, progress=progress_bar())
    for law in laws:
        s = result[law]
        print(f"{law}: {s['passed']}/{s['cases']} passed, {s['diverged']} diverged, "
              f"{s['false_switches']} false switches, {s['wall_time_s']:.1f} s")
    print(f"results: {out}/sweep.json\ncases:   {out}/cases.csv\nreport:  {out}/report.md")
    return 0
