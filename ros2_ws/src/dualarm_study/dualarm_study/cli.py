"""`dualarm`: the project's command line.

Bad input (a malformed file, an unknown controller, a wrong argument, a bag a report
cannot use; any DualarmError, dualarm_msgs_util.errors) ends with status 2 and one line
naming the culprit, never a traceback. Anything else is a bug: it propagates with its
traceback (Python's status 1), a ValueError or a numpy error included.
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from dualarm_msgs_util.domains import MAX_DOMAIN_ID, domain_id_arg, domain_id_or_env
from dualarm_msgs_util.errors import ConfigError, DualarmError

EXIT_USAGE = 2
#: 128 + the signal's number, as a shell reports a process its signal ended.
EXIT_INTERRUPTED = 128 + signal.SIGINT
EXIT_TERMINATED = 128 + signal.SIGTERM
#: Modules adding verbs: each has `register(subparsers)` setting `func` on its parsers.
VERB_MODULES: tuple[str, ...] = ("dualarm_study.bag_cli", "dualarm_study.sweep_cli")


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, status 2
        self.exit(EXIT_USAGE, f"dualarm: error: {message}\n")


def _progress_printer(stream=sys.stderr):
    state = {"last": -1.0}
    interactive = stream.isatty()

    def show(controller: str, t_s: float, total_s: float) -> None:
        pct = 100.0 * t_s / total_s if total_s else 100.0
        if interactive:
            stream.write(f"\r  {controller:>10}: {t_s:5.1f} / {total_s:.0f} s ({pct:3.0f} %)")
            if t_s >= total_s:
                stream.write("\n")
        elif pct >= state["last"] + 25.0 or t_s >= total_s:
            state["last"] = pct
            stream.write(f"  {controller}: {t_s:.1f} / {total_s:.0f} s ({pct:.0f} %)\n")
        if t_s >= total_s:
            state["last"] = -1.0
        stream.flush()

    return show


def _cmd_study(args: argparse.Namespace) -> int:
    from .experiment import HeadlessRunner
    from .runner import run_laws
    from .spec import check_laws, load_spec

    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not controllers:
        raise ConfigError("--controllers", "", "give at least one controller name")
    check_laws(controllers)
    # A bad ROS_DOMAIN_ID is refused before anything is written (a headless run has no use
    # for it; a --domain-id was checked by argparse even then: a typo does not pass).
    domain_id = None if args.headless else domain_id_or_env(args.domain_id)
    out = Path(args.out or f"runs/{time.strftime('%Y%m%d-%H%M%S')}")
    where = "headless" if args.headless else "over the node graph (lockstep)"
    print(f"dualarm study {where}: {', '.join(controllers)} -> {out}", file=sys.stderr)
    spec = load_spec(args.scenario, args.description, args.config, simulator=args.simulator,
                     gain_set=args.gain_set, direction_mode=args.direction_mode)
    if args.headless:  # no middleware: rclpy is not even imported
        runner = HeadlessRunner()
    else:
        from .graph_study import GraphRunner

        runner = GraphRunner(out, domain_id=domain_id)
    try:
        metrics = run_laws(spec, controllers, runner, out,
                           progress=None if args.quiet else _progress_printer())
    except KeyboardInterrupt as stop:
        if not args.headless:  # what GraphRunner guarantees on every way out
            stop.add_note("node processes stopped, bags closed")
        raise
    print((out / "report.md").read_text())
    for name in controllers:
        rt = metrics[name].get("realtime_factor")
        if rt:
            print(f"{name}: {rt:.1f}x real time", file=sys.stderr)
    print(f"metrics: {out / 'metrics.json'}\nreport:  {out / 'report.md'}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="dualarm", description="Synchronous dual-arm control studies.")
    sub = parser.add_subparsers(dest="verb", required=True, parser_class=_Parser)
    study = sub.add_parser("study", help="run the paper's study and write metrics and a report")
    study.add_argument("--headless", action="store_true",
                       help="run plant and laws in one process, without middleware")
    study.add_argument("--controllers", default="proposed,ssmc",
                       help="comma-separated laws (proposed, ssmc, ssmc_tde, ctc); "
                            "default proposed,ssmc")
    study.add_argument("--scenario", help="scenario file (default config/study_paper.yaml)")
    study.add_argument("--description", help="dual-arm description (default config/dualarm.yaml)")
    study.add_argument("--config", help="controller parameters (default config/controller.yaml)")
    study.add_argument("--simulator", help="simulator settings that differ from their "
                                           "defaults (default config/simulator.yaml)")
    study.add_argument("--gain-set", help="gain set in the controller file (default: its gain_set)")
    study.add_argument("--direction-mode", choices=("robust", "paper"), default=None,
                       help="direction adaptation: robust or the paper's literal Nussbaum "
                            "law (default: the controller file's direction_mode)")
    study.add_argument("--out", help="output folder (default runs/<timestamp>)")
    study.add_argument("--quiet", action="store_true", help="no progress output")
    study.add_argument("--domain-id", type=domain_id_arg, default=None,
                       help=f"DDS domain 0..{MAX_DOMAIN_ID} (default: ROS_DOMAIN_ID, else one "
                            "per process)")
    study.set_defaults(func=_cmd_study)
    from . import graph_cli

    graph_cli.register(sub)
    for module in VERB_MODULES:
        importlib.import_module(module).register(sub)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread as Ctrl-C raises KeyboardInterrupt, so every
    `finally` runs: node processes are stopped and bags are closed readable.

    A verb adds what is true once it has stopped as a note on the exception
    (``add_note``: "bags closed", "no fault was set"); the stop line says only that.
    """


def _stop_requested(signum: int, _frame: object) -> None:
    # One stop is enough: a second signal must not interrupt the clean-up it started.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    raise Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def _stopped(stop: KeyboardInterrupt) -> int:
    """Say what stopped the verb, and what its notes say is true now; 130 or 143.

    Every verb said "node processes stopped, bags closed", true only of a graph study:
    `dualarm fault` has neither, a headless study no nodes.
    """
    terminated = isinstance(stop, Terminated)
    said = ["terminated (SIGTERM)" if terminated else "interrupted",
            *getattr(stop, "__notes__", ())]
    sys.stderr.write(f"dualarm: {'; '.join(said)}\n")
    return EXIT_TERMINATED if terminated else EXIT_INTERRUPTED


def main(argv: Sequence[str] | None = None) -> int:
    """Run one verb: its status, 2 and one line for bad input (a DualarmError), 130/143
    when stopped by a signal; any other exception propagates with its traceback."""
    args = build_parser().parse_args(argv)
    old = ({sig: signal.signal(sig, _stop_requested) for sig in (signal.SIGINT, signal.SIGTERM)}
           if threading.current_thread() is threading.main_thread() else {})
    try:
        return args.func(args)
    except DualarmError as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        sys.stderr.write(f"dualarm: error: {message}\n")
        return EXIT_USAGE
    except KeyboardInterrupt as stop:
        return _stopped(stop)
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


if __name__ == "__main__":
    sys.exit(main())
