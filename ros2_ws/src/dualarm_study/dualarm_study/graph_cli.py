"""`dualarm up` (the graph as separate processes) and `dualarm fault` (inject by hand)."""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import tempfile
import time
from pathlib import Path

from dualarm_msgs_util.dds import localhost_discovery
from dualarm_msgs_util.domains import MAX_DOMAIN_ID, domain_id_arg, domain_id_or_env
from dualarm_msgs_util.errors import ConfigError, GraphError
from dualarm_msgs_util.stamps import MAX_STAMP_S

FAULT_MATCH_TIMEOUT_S = 10.0
#: How often `dualarm up` looks at its node processes and the simulator's events (wall s).
UP_POLL_S = 0.2
#: The node whose parameters hold the fault state.
SCENARIO_NODE = "/scenario"
#: The scenario node's fault parameters: <kind>.<joint or arm>[.<field>].
FAULT_KINDS = ("direction", "friction", "wrench", "mass_scale")


def register(sub: argparse._SubParsersAction) -> None:
    up = sub.add_parser("up", help="start simulator, controller and scenario as processes")
    up.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    up.add_argument("--law", default="", help="control law (default: the controller file's)")
    up.add_argument("--scenario", help="scenario file (default config/study_paper.yaml)")
    up.add_argument("--description", help="dual-arm description (default config/dualarm.yaml)")
    up.add_argument("--config", help="controller parameters (default config/controller.yaml)")
    up.add_argument("--simulator", help="simulator settings that differ from their defaults "
                                        "(default config/simulator.yaml)")
    up.add_argument("--gain-set", default="")
    up.add_argument("--domain-id", type=domain_id_arg, default=None,
                    help=f"DDS domain 0..{MAX_DOMAIN_ID} (default ROS_DOMAIN_ID, else 0)")
    up.add_argument("--duration", type=_sim_seconds, default=0.0,
                    help="stop everything once sim time reaches this (s; 0: until Ctrl-C)")
    up.set_defaults(func=_cmd_up)

    fault = sub.add_parser("fault", help="set faults on the running graph (the scenario "
                                         "node's parameters)")
    fault.add_argument("--direction", action="append", default=[], metavar="JOINT=GAIN",
                       help="control-direction gain, e.g. arm1_joint1=-1 (repeatable)")
    fault.add_argument("--wrench", action="append", default=[],
                       metavar="ARM=FX,FY,FZ[,TX,TY,TZ]", help="tool wrench in world axes")
    fault.add_argument("--friction", action="append", default=[],
                       metavar="JOINT=FV,FC[,EPS]", help="friction of a joint ('default': all)")
    fault.add_argument("--mass-scale", action="append", default=[], metavar="ARM=S")
    fault.add_argument("--at", type=_sim_seconds, default=None,
                       help="wait for this sim time (s, from /clock) before setting "
                            "(default: now)")
    fault.add_argument("--domain-id", type=domain_id_arg, default=None,
                       help=f"DDS domain 0..{MAX_DOMAIN_ID} (default ROS_DOMAIN_ID, else 0)")
    fault.set_defaults(func=_cmd_fault)


def _sim_seconds(text: str) -> float:
    """--duration, --at: a sim time a ROS stamp holds, 0..MAX_STAMP_S s (`--at nan` or
    `--at 1e300` waited for ever: /clock never gets there)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected seconds, got {text!r}") from None
    if not (math.isfinite(value) and 0 <= value <= MAX_STAMP_S):
        raise argparse.ArgumentTypeError(f"must be a sim time 0..{MAX_STAMP_S} s (what a ROS "
                                         f"stamp holds), got {text!r}")
    return value


class SimulatorStopWatch:
    """Notes the simulator's latched "stopped" event on /study/events (sent when it
    reaches stop_after_s), for `dualarm up --duration`.

    Latched, so a lockstep run that ends before the watch is discovered still counts;
    following /clock (volatile) missed such runs and waited forever.
    """

    def __init__(self, node) -> None:
        from std_msgs.msg import String

        from dualarm_msgs_util import topics

        #: Sim time (s) the simulator stopped at; None while it runs.
        self.stopped_at_s: float | None = None
        node.create_subscription(String, topics.STUDY_EVENTS.name, self._on_event,
                                 topics.STUDY_EVENTS.qos)

    def _on_event(self, msg) -> None:
        try:
            event = json.loads(msg.data)
        except ValueError:
            return  # not an event of ours
        if isinstance(event, dict) and event.get("event") == "stopped":
            self.stopped_at_s = float(event.get("t_s", 0.0))


def _watch_node(domain_id: int | None):
    """`dualarm up`'s own node (its own context, no signal handlers: up handles them)."""
    import rclpy
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=[], domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    return Node("dualarm_up")


def _cmd_up(args: argparse.Namespace) -> int:
    from dualarm_msgs_util.graph_guard import check_domain_free

    from .node_processes import spawn_nodes
    from .spec import check_laws, load_spec

    args.domain_id = domain_id_or_env(args.domain_id)
    if args.law:
        check_laws([args.law])
    spec = load_spec(args.scenario, args.description, args.config, simulator=args.simulator,
                     gain_set=args.gain_set or None)
    params = spec.node_parameters(args.law)
    # A lockstep graph of its own: the controller is the one reader each side waits for.
    params["simulator"].update(mode=args.mode, wait_for_scenario=args.mode == "lockstep",
                               stop_after_s=args.duration, min_state_subscribers=1)
    params["controller"].update(publish_ros2_control=True, min_command_subscribers=1)
    localhost_discovery()
    check_domain_free(args.domain_id)
    # The nodes' parameter file lives as long as they do.
    with tempfile.TemporaryDirectory(prefix="dualarm_up_") as folder:
        return _run_up(args, spawn_nodes(params, args.domain_id, params_dir=Path(folder)))


def _run_up(args: argparse.Namespace, procs: list) -> int:
    """Watch the node processes until Ctrl-C, --duration or one of them ends; stop them."""
    import rclpy

    from dualarm_msgs_util.node_main import SIGNAL_EXIT_BASE, take_all

    from .node_processes import stop_processes

    domain = args.domain_id if args.domain_id is not None else 0
    print(f"dualarm up: {', '.join(n for n, _ in procs)} running in {args.mode} mode on domain "
          f"{domain}; Ctrl-C stops them", file=sys.stderr)
    stopping = {"now": False}
    stopped_by: list[int] = []

    def stop(signum: int, _frame: object = None) -> None:
        stopping["now"] = True
        stopped_by.append(signum)

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    node = _watch_node(args.domain_id) if args.duration > 0 else None
    watch = SimulatorStopWatch(node) if node is not None else None
    status = 0
    try:
        while not stopping["now"]:
            for name, proc in procs:
                code = proc.poll()
                if code is not None:
                    print(f"dualarm up: the {name} node exited with status {code}",
                          file=sys.stderr)
                    stopping["now"] = True
                    status = code or status
            if node is not None:
                take_all([node])
            if watch is not None and watch.stopped_at_s is not None:
                print(f"dualarm up: sim time reached --duration {args.duration:g} s "
                      f"(simulator stopped at {watch.stopped_at_s:g} s)", file=sys.stderr)
                stopping["now"] = True
            time.sleep(UP_POLL_S)
    finally:
        stop_processes(procs)
        if node is not None:
            node.destroy_node()
            rclpy.try_shutdown()
    if stopped_by:  # a shell's status for a signal: 130 after Ctrl-C, 143 after SIGTERM
        print(f"dualarm up: stopped by {signal.Signals(stopped_by[0]).name}; the node "
              "processes are stopped", file=sys.stderr)
        return SIGNAL_EXIT_BASE + stopped_by[0]
    return status


def _pairs(values: list[str], flag: str) -> list[tuple[str, list[float]]]:
    """NAME=VALUE[,VALUE...] items of a repeatable flag; a name given twice is refused
    (the last value silently won, so a typo in a long command line went unseen).

    Raises:
        ConfigError: naming the flag and the item.
    """
    out = []
    seen: set[str] = set()
    for item in values:
        key, sep, rest = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"{flag} {item!r}", "", "expected NAME=VALUE[,VALUE...]")
        if key in seen:
            raise ConfigError(f"{flag} {key}", "", "given more than once; give each once")
        seen.add(key)
        try:
            numbers = [float(x) for x in rest.split(",")]
        except ValueError:
            raise ConfigError(f"{flag} {item!r}", "", "values must be numbers") from None
        out.append((key, numbers))
    return out


def fault_fields_from_args(args: argparse.Namespace) -> dict:
    """`dualarm fault`'s flags as fault fields (kind -> joint or arm -> value); ConfigError
    naming the flag for a malformed or repeated entry."""
    fields: dict = {}
    for joint, (gain, *extra) in _pairs(args.direction, "--direction"):
        if extra:
            raise ConfigError(f"--direction {joint}", "", "one gain expected")
        fields.setdefault("direction", {})[joint] = gain
    for arm, values in _pairs(args.wrench, "--wrench"):
        if len(values) not in (3, 6):
            raise ConfigError(f"--wrench {arm}", "", "expected 3 (force) or 6 (force, "
                                                     "torque) numbers")
        fields.setdefault("wrench", {})[arm] = {"force_n": values[:3],
                                               "torque_nm": (values[3:] or [0.0, 0.0, 0.0])}
    for joint, values in _pairs(args.friction, "--friction"):
        if len(values) not in (2, 3):
            raise ConfigError(f"--friction {joint}", "", "expected FV,FC[,EPS]")
        entry = {"viscous_nm_s_rad": values[0], "coulomb_nm": values[1]}
        if len(values) == 3:
            entry["epsilon_rad_s"] = values[2]
        fields.setdefault("friction", {})[joint] = entry
    for arm, (scale, *extra) in _pairs(args.mass_scale, "--mass-scale"):
        if extra:
            raise ConfigError(f"--mass-scale {arm}", "", "one factor expected")
        fields.setdefault("mass_scale", {})[arm] = scale
    if not fields:
        raise ConfigError("", "", "give at least one of --direction, --wrench, --friction, "
                                  "--mass-scale")
    return fields


def fault_parameters_from_fields(fields: dict, joints: list[str]) -> list[tuple[str, object]]:
    """`dualarm fault`'s fields as the scenario node's parameters (name, value), each once.

    A friction entry named 'default' applies to every joint in ``joints`` not given its
    own entry (before, the flag given last won for that joint).
    """
    out: list[tuple[str, object]] = []
    for joint, gain in fields.get("direction", {}).items():
        out.append((f"direction.{joint}", float(gain)))
    friction = fields.get("friction", {})
    for key, entry in friction.items():
        for joint in ([j for j in joints if j not in friction] if key == "default" else [key]):
            out += [(f"friction.{joint}.{k}", float(v)) for k, v in entry.items()]
    for arm, entry in fields.get("wrench", {}).items():
        out += [(f"wrench.{arm}.{k}", [float(x) for x in v]) for k, v in entry.items()]
    for arm, scale in fields.get("mass_scale", {}).items():
        out.append((f"mass_scale.{arm}", float(scale)))
    return out


def _cmd_fault(args: argparse.Namespace) -> int:
    """Set the scenario node's fault parameters (what `ros2 param set` would do).

    All values go in one SetParametersAtomically request: the scenario node validates
    them together and either takes them all (one fault message, one onset) or none.
    """
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    from rclpy.signals import SignalHandlerOptions

    from dualarm_msgs_util.node_main import spin_until

    fields = fault_fields_from_args(args)
    domain_id = domain_id_or_env(args.domain_id)
    localhost_discovery()
    # The CLI's handlers alone turn SIGINT/SIGTERM into KeyboardInterrupt/Terminated (with
    # rclpy's, SIGTERM could end the wait as a plain KeyboardInterrupt: status 130).
    rclpy.init(args=[], domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    requested = False
    try:
        node = Node("dualarm_fault", parameter_overrides=[Parameter("use_sim_time",
                                                                    value=True)])
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        client = AsyncParameterClient(node, SCENARIO_NODE)
        if not spin_until(executor, client.services_are_ready, FAULT_MATCH_TIMEOUT_S):
            raise GraphError(f"{SCENARIO_NODE}: no scenario node answered within "
                             f"{FAULT_MATCH_TIMEOUT_S:g} s (is the graph running on this "
                             "domain?)")
        listed = _wait(executor, client.list_parameters(list(FAULT_KINDS))).result.names
        joints = [n.partition(".")[2] for n in listed if n.startswith("direction.")]
        params = [Parameter(n, value=v) for n, v in fault_parameters_from_fields(fields,
                                                                                  joints)]
        for p in params:
            if p.name not in listed:
                raise ConfigError(SCENARIO_NODE, p.name, "no such fault parameter (joints: "
                                  f"{', '.join(joints)}; arms: {', '.join(_arms(listed))})")
        if args.at is not None:
            print(f"waiting for sim time {args.at:g} s", file=sys.stderr)
            if not spin_until(executor,
                              lambda: node.get_clock().now().nanoseconds / 1e9 >= args.at):
                raise KeyboardInterrupt  # the context is gone: stop as if interrupted
        requested = True
        result = _wait(executor, client.set_parameters_atomically(params)).result
        if not result.successful:
            raise ConfigError(SCENARIO_NODE, "", f"refused the fault, nothing was changed: "
                                                 f"{result.reason}")
        t_s = node.get_clock().now().nanoseconds / 1e9
        print(f"fault set at t = {t_s:.3f} s: "
              + ", ".join(f"{p.name} = {p.value}" for p in params))
        executor.shutdown(2.0)
    except KeyboardInterrupt as stop:
        stop.add_note("the fault was sent: see /scenario's parameters" if requested
                      else "no fault was set")
        raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def _arms(names: list[str]) -> list[str]:
    return [n.partition(".")[2] for n in names if n.startswith("mass_scale.")]


def _wait(executor, future):
    """Spin until a parameter-service future is done; its result."""
    from dualarm_msgs_util.node_main import spin_until

    if not spin_until(executor, future.done, FAULT_MATCH_TIMEOUT_S):
        raise GraphError(f"{SCENARIO_NODE}: no answer within {FAULT_MATCH_TIMEOUT_S:g} s")
    return future.result()
