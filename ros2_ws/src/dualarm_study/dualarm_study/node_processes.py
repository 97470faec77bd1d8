"""The graph's node processes: each node through its entry point, started with one
parameter file that rcl loads into each, supervised, and stopped with SIGINT."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from rclpy.parameter import Parameter

from dualarm_msgs_util.config import write_parameter_file
from dualarm_msgs_util.dds import localhost_discovery
from dualarm_msgs_util.node_main import supervised_env

#: The parameter file a run's nodes are started with (in its log folder).
PARAMETER_FILE = "parameters.yaml"


def _executable(module: str, script: str) -> list[str]:
    """The node's console script next to this Python when installed, else `python -m`."""
    candidate = Path(sys.executable).with_name(script)
    return [str(candidate)] if candidate.exists() else [sys.executable, "-m", module]


NODE_PROCESSES = (
    ("scenario", "dualarm_sim.scenario_node", "scenario"),
    ("controller", "dualarm_controller.controller_node", "controller"),
    ("simulator", "dualarm_sim.simulator_node", "simulator"),
)


def overrides(parameters: dict) -> list[Parameter]:
    """Flat parameters as rclpy overrides ('' keeps the node's default)."""
    return [Parameter(k, value=v) for k, v in parameters.items() if v != ""]


def params_file_args(*paths: str | os.PathLike[str]) -> list[str]:
    """The ROS arguments that have rcl load the parameter files ``paths`` into a node."""
    return ["--ros-args", *(arg for path in paths for arg in ("--params-file", str(path)))]


def spawn_nodes(params: dict[str, dict], domain_id: int | None,
                log_dir: Path | None = None,
                params_dir: Path | None = None) -> list[tuple[str, subprocess.Popen]]:
    """Start the graph's node processes with ``params`` (StudySpec.node_parameters:
    node name or `/**` -> parameters), written as one parameter file into ``params_dir``
    (default ``log_dir``) that rcl loads into each node.

    Each is supervised: it stops by itself if this process dies, even by SIGKILL.
    Output goes to ``log_dir/<node>.log``, else to our own stderr.
    """
    folder = params_dir if params_dir is not None else log_dir
    if folder is None:
        raise ValueError("spawn_nodes: a folder for the parameter file is needed")
    args = params_file_args(write_parameter_file(params, Path(folder) / PARAMETER_FILE))
    localhost_discovery()
    env = supervised_env(dict(os.environ))
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    procs = []
    for name, module, script in NODE_PROCESSES:
        cmd = _executable(module, script) + args
        if log_dir is None:
            procs.append((name, subprocess.Popen(cmd, env=env)))
            continue
        with (log_dir / f"{name}.log").open("w") as log:
            procs.append((name, subprocess.Popen(cmd, env=env, stdout=log,
                                                 stderr=subprocess.STDOUT)))
    return procs


def stop_processes(procs: list[tuple[str, subprocess.Popen]], timeout_s: float = 10.0) -> None:
    for _, proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout_s
    for _, proc in procs:
        try:
            proc.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
