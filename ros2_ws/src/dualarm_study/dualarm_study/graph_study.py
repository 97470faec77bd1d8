"""The study over the real node graph, in lockstep: scenario, controller and simulator
nodes (in this process or each in its own), observed by a collector node.

GraphRunner is the runner.Runner of `dualarm study`: one graph per law on one domain,
its nodes given the StudySpec's parameters (lockstep_parameters) in one parameter file
that rcl loads into each (`--ros-args --params-file`, logs/<law>/parameters.yaml of the
run; node_processes starts and stops them). The collector (graph_collector) rebuilds
the run from the topics (analysis.assemble) and applies the headless runner's
divergence test to every state, so a graph run and a headless run of the same
StudySpec produce the same metrics.
"""

from __future__ import annotations

import dataclasses
import subprocess
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from dualarm_msgs_util import topics
from dualarm_msgs_util.config import write_parameter_file
from dualarm_msgs_util.dds import localhost_discovery
from dualarm_msgs_util.domains import STUDY_DOMAINS, claim_domain_id, env_domain_id
from dualarm_msgs_util.errors import BagError
from dualarm_msgs_util.graph_guard import check_domain_free
from dualarm_msgs_util.node_main import HeldStop, held_stop_signals, take_all

from .analysis.metrics import RunSamples
from .graph_collector import StudyCollector, spin_collector
from .node_processes import (
    PARAMETER_FILE,
    node_exit_error,
    params_file_args,
    spawn_nodes,
    stop_processes,
)
from .runner import RunProgress
from .spec import StudySpec

#: How long the recorder may take to catch up with the collector at the end (s).
DRAIN_TIMEOUT_S = 10.0
#: An observer that found nothing to take waits this long (wall s) before looking again:
#: short against a lockstep period (about 1 ms), long enough to leave the cores alone.
OBSERVE_IDLE_S = 0.0002
#: Readers of /joint_states each side of a lockstep study waits for: the controller and
#: the collector (a recorder adds one).
STUDY_READERS = 2


def lockstep_parameters(spec: StudySpec, law: str, readers: int = STUDY_READERS
                        ) -> dict[str, dict[str, Any]]:
    """The nodes' parameters for one lockstep run of `law`: the spec's, plus the
    lockstep set-up (the simulator and the controller wait for `readers`)."""
    params = spec.node_parameters(law)
    params["simulator"].update(mode="lockstep", wait_for_scenario=True,
                               stop_after_s=spec.duration_s, min_state_subscribers=readers)
    # Lockstep runs on the named, stamped commands alone; the controller answers only
    # once simulator and observers all hear it (a command sent before a reader matched
    # is lost for that reader).
    params["controller"].update(publish_ros2_control=False, min_command_subscribers=readers)
    return params


def _start_recorder(bag_dir: Path | None):
    if bag_dir is None:
        return None
    from dualarm_msgs_util.bag_recorder import Recorder

    return Recorder(Node("recorder"), bag_dir)


def run_in_process(spec: StudySpec, law: str, domain_id: int,
                   progress: RunProgress | None = None,
                   bag_dir: Path | None = None) -> StudyCollector:
    """All nodes and the collector on one executor in this process (the integration path).
    Stop signals are held as in run_multi_process, so the bag is closed on every path."""
    from dualarm_controller import controller_node
    from dualarm_sim import scenario_node, simulator_node

    with held_stop_signals() as held:
        localhost_discovery()
        rclpy.init(args=[], domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        executor = EventsExecutor()
        recorder = None
        try:
            collector = StudyCollector(spec)
            executor.add_node(collector.node)
            recorder = _start_recorder(bag_dir)
            if recorder is not None:
                executor.add_node(recorder.node)
            with tempfile.TemporaryDirectory(prefix="dualarm_params_") as folder:
                args = params_file_args(write_parameter_file(
                    lockstep_parameters(spec, law, _readers(bag_dir)),
                    Path(folder) / PARAMETER_FILE))
                for node_class in (scenario_node.ScenarioNode, controller_node.ControllerNode,
                                   simulator_node.SimulatorNode):
                    executor.add_node(node_class(cli_args=args))
            wait = _stoppable(lambda: executor.spin_once(0.05), held)
            spin_collector(wait, collector, progress, f"in-process study ({law})")
            _drain(wait, recorder, collector)
            return collector
        finally:
            if recorder is not None:
                recorder.close()
            nodes = executor.get_nodes()
            executor.shutdown(5.0)
            _destroy_nodes(nodes)
            rclpy.try_shutdown()


def _destroy_nodes(nodes: list[Node]) -> None:
    """Destroy a run's nodes before rclpy shuts down, so the next run on the same domain
    does not meet their endpoints (a node left alive kept matching, and the next run's
    lockstep counted it as a reader: its commands were lost)."""
    for node in nodes:
        node.destroy_node()


def _readers(bag_dir: Path | None) -> int:
    return STUDY_READERS + (bag_dir is not None)


def _drain(wait: Callable[[], None], recorder, collector: StudyCollector) -> None:
    """Let the recorder take what the collector has seen before the bag is closed."""
    if recorder is None:
        return
    wanted = len(collector.assembler.states)
    deadline = time.monotonic() + DRAIN_TIMEOUT_S
    while time.monotonic() < deadline and not (
            recorder.counts.get(topics.JOINT_STATES.name, 0) >= wanted
            and recorder.counts.get(topics.GROUND_TRUTH.name, 0) >= len(collector.assembler.truth)):
        wait()


def _observer(nodes: list[Node]) -> Callable[[], None]:
    """One round for nodes that only listen: take what is there, else nap briefly."""
    def wait() -> None:
        if not take_all(nodes):
            time.sleep(OBSERVE_IDLE_S)
    return wait


def run_multi_process(spec: StudySpec, law: str, domain_id: int,
                      progress: RunProgress | None = None,
                      log_dir: Path | None = None,
                      bag_dir: Path | None = None) -> StudyCollector:
    """Each node in its own process (through its entry point); collector and recorder here.
    The nodes' parameter file goes to ``log_dir``, else to a folder removed at the end.

    SIGINT/SIGTERM are held from before the bag is opened until it is closed: the loop
    acts on one between rounds, and one that comes while the nodes are being stopped or
    the bag closed acts once that is done (held_stop_signals). A handler raising wherever
    the signal landed skipped ``recorder.close()`` when it hit ``stop_processes``.
    """
    with held_stop_signals() as held:
        localhost_discovery()
        rclpy.init(args=[], domain_id=domain_id, signal_handler_options=SignalHandlerOptions.NO)
        scratch = (tempfile.TemporaryDirectory(prefix="dualarm_params_") if log_dir is None
                   else None)
        procs: list[tuple[str, subprocess.Popen]] = []
        recorder = None
        observers: list[Node] = []
        try:
            collector = StudyCollector(spec)
            observers.append(collector.node)
            recorder = _start_recorder(bag_dir)
            if recorder is not None:
                observers.append(recorder.node)
            # Collector and recorder only listen: they take whole batches without an executor.
            wait = _stoppable(_observer(observers), held)
            procs = spawn_nodes(lockstep_parameters(spec, law, _readers(bag_dir)), domain_id,
                                log_dir, Path(scratch.name) if scratch is not None else None)

            def alive() -> None:
                for name, proc in procs:
                    code = proc.poll()
                    if code is not None:
                        raise node_exit_error(name, code, log_dir)

            spin_collector(wait, collector, progress, f"study ({law})", alive)
            _drain(wait, recorder, collector)
            return collector
        finally:
            stop_processes(procs)
            if recorder is not None:
                recorder.close()
            _destroy_nodes(observers)
            rclpy.try_shutdown()
            if scratch is not None:
                scratch.cleanup()


def _stoppable(wait: Callable[[], None], held: HeldStop) -> Callable[[], None]:
    """``wait``, acting on a held stop signal first (the loop's safe point)."""
    def round_() -> None:
        held.deliver()
        wait()
    return round_


def default_domain_id() -> int:
    """ROS_DOMAIN_ID if set (checked: ConfigError naming it), else a free id of the
    studies' range, claimed with a lock file for the life of this process so that studies
    side by side never cross."""
    env = env_domain_id()
    if env is not None:
        return env
    return claim_domain_id(STUDY_DOMAINS)[0]


@dataclass
class GraphRunner:
    """runner.Runner over the node graph in lockstep: each law's graph on one domain (the
    given one, else ROS_DOMAIN_ID, else one claimed for this process), its nodes each in
    its own process (logs in out_dir/logs/<law>) or all in this one, recorded to
    out_dir/bags/<law> unless `record` is off."""

    out_dir: Path
    domain_id: int | None = None
    in_process: bool = False
    record: bool = True
    _domain: int | None = field(default=None, init=False, repr=False)

    def run(self, spec: StudySpec, law: str, progress: RunProgress | None = None) -> RunSamples:
        domain = self._claim_domain()
        bag_dir = self._bag_dir(law)
        started = time.perf_counter()
        if self.in_process:
            collector = run_in_process(spec, law, domain, progress, bag_dir)
        else:
            log_dir = Path(self.out_dir) / "logs" / law
            log_dir.mkdir(parents=True, exist_ok=True)
            collector = run_multi_process(spec, law, domain, progress, log_dir, bag_dir)
        wall_s = time.perf_counter() - started
        # In the loop: from the first state to the last sample (start-up excluded).
        loop_s = (collector.last_progress_wall - collector.first_state_wall
                  if collector.first_state_wall is not None else wall_s)
        return dataclasses.replace(collector.assembler.samples(), law=law, wall_time_s=wall_s,
                                   loop_wall_time_s=loop_s, bag=bag_dir)

    def meta(self) -> dict:
        return {"graph": {"rclpy": _rclpy_version(),
                          "rmw": rclpy.get_rmw_implementation_identifier(),
                          "domain_id": self._domain,
                          "processes": "in-process" if self.in_process else "one per node"}}

    def _claim_domain(self) -> int:
        """The domain, checked free of another graph once, before the first run."""
        if self._domain is None:
            domain = default_domain_id() if self.domain_id is None else self.domain_id
            localhost_discovery()
            check_domain_free(domain)
            self._domain = domain
        return self._domain

    def _bag_dir(self, law: str) -> Path | None:
        if not self.record:
            return None
        bag_dir = Path(self.out_dir) / "bags" / law
        bag_dir.parent.mkdir(parents=True, exist_ok=True)
        if bag_dir.exists():
            raise BagError(f"{bag_dir}: a bag is already there; choose another --out")
        return bag_dir


def _rclpy_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    for dist in ("ros-jazzy-rclpy", "ros-rclpy"):
        try:
            return version(dist)
        except PackageNotFoundError:
            continue
    return "system"
