"""`dualarm up` (the graph as separate processes) and `dualarm fault` (inject by hand)."""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

from dualarm_msgs_util.config import ConfigError

FAULT_MATCH_TIMEOUT_S = 10.0
FAULT_LINGER_S = 0.5


def register(sub: argparse._SubParsersAction) -> None:
    up = sub.add_parser("up", help="start simulator, controller and scenario as processes")
    up.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime")
    up.add_argument("--law", default="", help="control law (default: the controller file's)")
    up.add_argument("--scenario", help="scenario file (default config/study_paper.yaml)")
    up.add_argument("--description", help="dual-arm description (default config/dualarm.yaml)")
    up.add_argument("--config", help="controller parameters (default config/controller.yaml)")
    up.add_argument("--gain-set", default="")
    up.add_argument("--domain-id", type=int, default=None,
                    help="DDS domain (default ROS_DOMAIN_ID, else 0)")
    up.add_argument("--duration", type=float, default=0.0,
                    help="stop after this much sim time (0: until Ctrl-C)")
    up.set_defaults(func=_cmd_up)

    fault = sub.add_parser("fault", help="inject a fault into a running simulator")
    fault.add_argument("--direction", action="append", default=[], metavar="JOINT=GAIN",
                       help="control-direction gain, e.g. arm1_joint1=-1 (repeatable)")
    fault.add_argument("--wrench", action="append", default=[],
                       metavar="ARM=FX,FY,FZ[,TX,TY,TZ]", help="tool wrench in world axes")
    fault.add_argument("--friction", action="append", default=[],
                       metavar="JOINT=FV,FC[,EPS]", help="friction of a joint ('default': all)")
    fault.add_argument("--mass-scale", action="append", default=[], metavar="ARM=S")
    fault.add_argument("--at", type=float, default=None,
                       help="onset in sim seconds (default: now, from /clock)")
    fault.add_argument("--domain-id", type=int, default=None)
    fault.set_defaults(func=_cmd_fault)


def _cmd_up(args: argparse.Namespace) -> int:
    from .graph_study import NODE_PROCESSES, _executable, config_for, ros_args, stop_processes

    study = config_for(args.law or "proposed", args.scenario, args.description, args.config,
                       args.gain_set)
    params = study.node_parameters()
    params["simulator"].update(mode=args.mode, wait_for_scenario=args.mode == "lockstep",
                               stop_after_s=args.duration)
    params["controller"]["law"] = args.law
    params["controller"]["publish_ros2_control"] = True
    env = dict(os.environ)
    if args.domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain_id)
    procs = []
    for name, module, script in NODE_PROCESSES:
        cmd = _executable(module, script) + ros_args(params[name])
        procs.append((name, subprocess.Popen(cmd, env=env)))
    print(f"dualarm up: {', '.join(n for n, _ in procs)} running in {args.mode} mode on domain "
          f"{env.get('ROS_DOMAIN_ID', '0')}; Ctrl-C stops them", file=sys.stderr)
    stopping = {"now": False}

    def stop(*_: object) -> None:
        stopping["now"] = True

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)
    status = 0
    while not stopping["now"]:
        for name, proc in procs:
            code = proc.poll()
            if code is not None:
                print(f"dualarm up: the {name} node exited with status {code}", file=sys.stderr)
                stopping["now"] = True
                status = code or status
        time.sleep(0.2)
    stop_processes(procs)
    return status


def _pairs(values: list[str], flag: str) -> list[tuple[str, list[float]]]:
    out = []
    for item in values:
        key, sep, rest = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{flag} {item!r}: expected NAME=VALUE[,VALUE...]")
        try:
            numbers = [float(x) for x in rest.split(",")]
        except ValueError:
            raise ValueError(f"{flag} {item!r}: values must be numbers") from None
        out.append((key, numbers))
    return out


def fault_fields_from_args(args: argparse.Namespace) -> dict:
    fields: dict = {}
    for joint, (gain, *extra) in _pairs(args.direction, "--direction"):
        if extra:
            raise ValueError(f"--direction {joint}: one gain expected")
        fields.setdefault("direction", {})[joint] = gain
    for arm, values in _pairs(args.wrench, "--wrench"):
        if len(values) not in (3, 6):
            raise ValueError(f"--wrench {arm}: expected 3 (force) or 6 (force, torque) numbers")
        fields.setdefault("wrench", {})[arm] = {"force_n": values[:3],
                                               "torque_nm": (values[3:] or [0.0, 0.0, 0.0])}
    for joint, values in _pairs(args.friction, "--friction"):
        if len(values) not in (2, 3):
            raise ValueError(f"--friction {joint}: expected FV,FC[,EPS]")
        entry = {"viscous_nm_s_rad": values[0], "coulomb_nm": values[1]}
        if len(values) == 3:
            entry["epsilon_rad_s"] = values[2]
        fields.setdefault("friction", {})[joint] = entry
    for arm, (scale, *extra) in _pairs(args.mass_scale, "--mass-scale"):
        if extra:
            raise ValueError(f"--mass-scale {arm}: one factor expected")
        fields.setdefault("mass_scale", {})[arm] = scale
    if not fields:
        raise ValueError("give at least one of --direction, --wrench, --friction, --mass-scale")
    return fields


def _cmd_fault(args: argparse.Namespace) -> int:
    from dualarm_msgs_util import runtime as rt
    from dualarm_msgs_util import topics
    from dualarm_sim.faults import encode

    fields = fault_fields_from_args(args)
    rt.init(args=[], domain_id=args.domain_id)
    try:
        node = rt.create_node("dualarm_fault", parameter_overrides={"use_sim_time": True})
        string = rt.message_type(topics.FAULTS.ros_type)
        pub = node.create_publisher(string, topics.FAULTS.name, topics.FAULTS.qos)
        executor = rt.Executor()
        executor.add_node(node)
        matched = executor.spin_until(lambda: pub.get_subscription_count() > 0,
                                      FAULT_MATCH_TIMEOUT_S)
        if not matched:
            raise ConfigError(topics.FAULTS.name, "",
                              f"no simulator subscribed within {FAULT_MATCH_TIMEOUT_S:g} s")
        executor.spin_until(lambda: node.get_clock().now().nanoseconds > 0, 1.0)
        onset = args.at if args.at is not None else node.get_clock().now().nanoseconds / 1e9
        text = encode(onset, fields, complete=False, source="manual", phase="manual")
        pub.publish(string(data=text))
        executor.spin_until(lambda: False, FAULT_LINGER_S)  # let reliable delivery finish
        print(f"fault sent for t = {onset:.3f} s: {text}")
        executor.shutdown(2.0)
    finally:
        rt.shutdown()
    return 0
