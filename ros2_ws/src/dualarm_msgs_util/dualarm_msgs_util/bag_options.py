"""The command-line options of the recorder and the replayer.

Their entry points (`recorder`, `replayer`) and the CLI's `dualarm record` / `replay`
share them. No middleware: the CLI builds its whole parser, and runs its headless verbs,
without ROS installed.
"""

from __future__ import annotations

import argparse
import math

from .config import DEFAULT_DESCRIPTION_FILE
from .domains import MAX_DOMAIN_ID, domain_id_arg

#: Bag storages, by the name --storage takes (rosbags' plugins in bag_writer.py).
STORAGE_NAMES = ("mcap", "sqlite3")
DEFAULT_STORAGE = "mcap"
#: Replay in lockstep: how long to wait for each answer, and for subscribers (s).
DEFAULT_TIMEOUT_S = 10.0
DEFAULT_WAIT_S = 5.0


def add_record_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--topics", nargs="+", metavar="TOPIC",
                        help="topics to record (default: the graph's topics and every arm's "
                             "/<arm>_effort_controller/commands)")
    parser.add_argument("--storage", choices=STORAGE_NAMES, default=DEFAULT_STORAGE,
                        help="bag storage (default mcap, as Jazzy)")
    parser.add_argument("--out", help="new bag folder (default bags/<timestamp>)")
    parser.add_argument("--domain-id", type=domain_id_arg,
                        help=f"ROS domain id 0..{MAX_DOMAIN_ID} (default ROS_DOMAIN_ID)")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="stop after S seconds of wall time (default: until SIGINT/SIGTERM)")
    parser.add_argument("--description", help="dual-arm description naming the arms "
                                               f"(default {DEFAULT_DESCRIPTION_FILE})")


def parse_rate(text: str) -> float:
    """--rate: a factor >= 0; 0 and inf mean as fast as possible."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or inf, got {text!r}") from None
    if value < 0 or math.isnan(value):
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def add_replay_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="bag folder (or its .mcap/.db3 file)")
    parser.add_argument("--topics", nargs="+", metavar="TOPIC",
                        help="topics to publish (default: all; --lockstep: /clock and "
                             "/joint_states)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--rate", type=parse_rate, default=1.0,
                      help="time scale (default 1.0; 0 or inf: as fast as possible)")
    mode.add_argument("--lockstep", action="store_true",
                      help="one /clock + /joint_states pair at a time, waiting for the "
                           "/effort_commands answering it")
    parser.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, metavar="S",
                        help=f"lockstep: wait this long for each answer "
                             f"(default {DEFAULT_TIMEOUT_S:g} s)")
    parser.add_argument("--wait", type=float, default=DEFAULT_WAIT_S, metavar="S",
                        help="wait this long for subscribers before starting "
                             f"(default {DEFAULT_WAIT_S:g} s)")
    parser.add_argument("--domain-id", type=domain_id_arg,
                        help=f"ROS domain id 0..{MAX_DOMAIN_ID} (default ROS_DOMAIN_ID)")
