"""`dualarm record | replay | report | bag info | bag recover`: the bag verbs of the CLI.

Registered through dualarm_study.cli.VERB_MODULES; bad input raises a DualarmError
(BagError for a bag, ConfigError for an option, GraphError when no graph answers a
replay), which the CLI turns into one line and status 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from dualarm_msgs_util.bag_options import add_record_arguments, add_replay_arguments


def _cmd_record(args: argparse.Namespace) -> int:
    from dualarm_msgs_util.recorder_node import run_record

    return run_record(args)


def _cmd_replay(args: argparse.Namespace) -> int:
    from dualarm_msgs_util.replayer_node import run_replay

    return run_replay(args)


def _cmd_report(args: argparse.Namespace) -> int:
    from .analysis.from_bag import report_from_bags
    from .analysis.report import markdown_report

    out = Path(args.out or f"runs/report-{time.strftime('%Y%m%d-%H%M%S')}")
    metrics = report_from_bags(args.bags, out, figures=not args.no_figures)
    print(markdown_report(metrics, title="dualarm report from bags"))
    print(f"metrics: {out / 'metrics.json'}\nreport:  {out / 'report.md'}", file=sys.stderr)
    return 0


def _cmd_bag_info(args: argparse.Namespace) -> int:
    from dualarm_msgs_util.bag import bag_counts, read_bag
    from dualarm_msgs_util.stamps import NS_PER_S

    contents = read_bag(args.bag)
    counts = bag_counts(contents)
    stamps = [t for _, t, _ in contents.messages]
    span = f", {(stamps[-1] - stamps[0]) / NS_PER_S:.3f} s from t = " \
        f"{stamps[0] / NS_PER_S:.3f} s" if stamps else ""
    print(f"{contents.path}: {contents.storage}, complete, {len(stamps)} messages{span}")
    width = max((len(n) for n in counts), default=0)
    type_width = max((len(t.ros_type) for t in contents.topics.values()), default=0)
    for name, topic in contents.topics.items():
        print(f"  {name:<{width}}  {topic.ros_type:<{type_width}}  {counts[name]:>8}")
    return 0


def _cmd_bag_recover(args: argparse.Namespace) -> int:
    from dualarm_msgs_util.bag_recovery import recover_bag

    print(recover_bag(args.bag).describe())
    return 0


def register(subparsers: Any) -> None:
    """Add the record, replay, report and bag verbs."""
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
    bag = subparsers.add_parser("bag", help="inspect a bag, or complete one whose recorder "
                                            "was killed")
    verbs = bag.add_subparsers(dest="bag_verb", metavar="{info,recover}", required=True)
    info = verbs.add_parser("info", help="storage, topics and message counts (reads it all)")
    info.add_argument("bag", metavar="BAG", help="bag folder")
    info.set_defaults(func=_cmd_bag_info)
    recover = verbs.add_parser(
        "recover", help="rebuild a complete bag (index, metadata.yaml) from what a killed "
                        "recorder wrote; a bag that reads fully is left alone",
        description="Rebuild a complete, readable bag from what a killed recorder wrote: "
                    "every whole mcap chunk (or committed sqlite3 row) is kept, the "
                    "incomplete end is discarded and counted; the damaged file stays "
                    "beside the new one as <file>.damaged. A bag that reads fully is left "
                    "alone.")
    recover.add_argument("bag", metavar="BAG", help="bag folder (or its .mcap/.db3 file)")
    recover.set_defaults(func=_cmd_bag_recover)

