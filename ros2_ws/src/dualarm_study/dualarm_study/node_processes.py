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
from dualarm_msgs_util.node_main import EXIT_CONFIG, supervised_env

from .graph_collector import GraphStudyError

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


#: The line a node's main writes before it exits EXIT_CONFIG (node_main.run_node).
NODE_ERROR_PREFIX = "error: "


def node_exit_error(name: str, code: int, log_dir: Path | None) -> Exception:
    """What it means that the node process `name` ended during a study with status `code`.

    EXIT_CONFIG is the node's own refusal (bad parameters, another graph on the domain):
    a GraphStudyError quoting its one line from ``log_dir/<name>.log``. A signal (a
    negative status: the OOM killer's SIGKILL) or a stop from outside (0) is the
    environment: a GraphStudyError too. Any other status is a bug in the node (Python's 1
    after its traceback): a RuntimeError pointing at that traceback, so that the study
    does not report it as the user's bad input.
    """
    log = log_dir / f"{name}.log" if log_dir is not None else None
    where = f" (see {log})" if log is not None else ""
    if code == EXIT_CONFIG:
        said = _last_error_line(log)
        return GraphStudyError(f"the {name} node exited with status {code}"
                               + (f": {said}" if said else "") + where)
    if code <= 0:
        how = f"was stopped by {_signal_name(-code)}" if code else "exited with status 0"
        return GraphStudyError(f"the {name} node {how}{where}")
    return RuntimeError(f"the {name} node failed with status {code}, an internal error: its "
                        f"traceback is in {log if log is not None else 'the output above'}")


def _last_error_line(log: Path | None) -> str:
    """The last `error: ...` line of a node's log, without its prefix ("" if none)."""
    try:
        lines = log.read_text(errors="replace").splitlines() if log is not None else []
    except OSError:
        return ""
    said = [ln[len(NODE_ERROR_PREFIX):] for ln in lines if ln.startswith(NODE_ERROR_PREFIX)]
    return said[-1] if said else ""


def _signal_name(signum: int) -> str:
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"
