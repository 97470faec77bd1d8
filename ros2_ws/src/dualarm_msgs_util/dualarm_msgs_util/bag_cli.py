"""`dualarm record | replay | report`: the bag verbs of the command line.

Registered through dualarm_controller.cli.VERB_MODULES; bad input raises
ConfigError/ValueError/OSError (BagError, ReplayError), which the CLI turns into one
line and status 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from .recorder_node import add_record_arguments, run_record
from .replayer_node import add_replay_arguments, run_replay


def _cmd_record(args: argparse.Namespace) -> int:
    return run_record(args)


def _cmd_replay(args: argparse.Namespace) -> int:
    return run_replay(args)


def _cmd_report(args: argparse.Namespace) -> int:
    from .analysis.from_bag import report_from_bags
    from .analysis.report import markdown_report

    out = Path(args.out or f"runs/report-{time.strftime('%Y%m%d-%H%M%S')}")
    metrics = report_from_bags(args.bags, out, figures=not args.no_figures)
    print(markdown_report(metrics, title="dualarm report from bags"))
    print(f"metrics: {out / 'metrics.json'}\nreport:  {out / 'report.md'}", file=sys.stderr)
    return 0


def register(subparsers: Any) -> None:
    """Add the record, replay and report verbs."""
    record = subparsers.add_parser("record", help="record the graph's topics to a bag")
    add_record_arguments(record)
    record.set_defaults(func=_cmd_record)
    replay = subparsers.add_parser("replay", help="publish a bag's topics onto the graph")
    add_replay_arguments(replay)
    replay.set_defaults(func=_cmd_replay)
    report = subparsers.add_parser("report", help="metrics, report and figures from bags")
    report.add_argument("bags", nargs="+", metavar="BAG", help="one bag per controller run")
    report.add_argument("--out", help="output folder (default runs/report-<timestamp>)")
    report.add_argument("--no-figures", action="store_true", help="metrics and report only")
    report.set_defaults(func=_cmd_report)

