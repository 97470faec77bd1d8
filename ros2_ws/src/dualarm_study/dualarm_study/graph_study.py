"""The study over the real node graph, in lockstep: scenario, controller and simulator
nodes (in this process or each in its own), observed by a collector node.

GraphRunner is the runner.Runner of `dualarm study`: one graph per law on one domain,
its nodes given the StudySpec's parameters (lockstep_parameters) in one parameter file
that rcl loads into each (`--ros-args --params-file`, logs/<law>/parameters.yaml of the
run). The collector
rebuilds the run from the topics (analysis.assemble) and applies the headless
runner's divergence test to every state, so a graph run and a headless run of the
same StudySpec produce the same metrics.
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dualarm_msgs_util import topics
from dualarm_msgs_util.config import write_parameter_file
from dualarm_msgs_util.dds import localhost_discovery
from dualarm_msgs_util.domains import STUDY_DOMAINS, claim_domain_id, env_domain_id
from dualarm_msgs_util.errors import BagError, GraphError
from dualarm_msgs_util.graph_guard import check_domain_free
from dualarm_msgs_util.joint_io import joint_state_to_arrays
from dualarm_msgs_util.node_main import (
    EXIT_CONFIG,
    HeldStop,
    held_stop_signals,
    supervised_env,
    take_all,
)
from dualarm_msgs_util.stamps import NS_PER_S, ns_to_s, period_ns_of, stamp_ns

from .analysis.assemble import RunAssembler
from .analysis.metrics import RunSamples
from .closed_loop import DivergenceLimits, lost_reason
from .runner import RunProgress
from .spec import StudySpec

STARTUP_TIMEOUT_S = 60.0
#: A lockstep step that takes longer than this (wall) means a node died or hung.
STALL_TIMEOUT_S = 20.0
#: How long the recorder may take to catch up with the collector at the end (s).
DRAIN_TIMEOUT_S = 10.0
#: An observer that found nothing to take waits this long (wall s) before looking again:
#: short against a lockstep period (about 1 ms), long enough to leave the cores alone.
OBSERVE_IDLE_S = 0.0002
#: Messages that make one sample: state, command, controller internals, ground truth.
SAMPLE_PARTS = 4
#: The parameter file a run's nodes are started with (in its log folder).
PARAMETER_FILE = "parameters.yaml"


#: Readers of /joint_states each side of a lockstep study waits for: the controller and
#: the collector (a recorder adds one).
STUDY_READERS = 2


class GraphStudyError(GraphError):
    """The graph did not come up or stopped answering, or one of its nodes refused to run
    (its one line is in the message); the message says which part."""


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


def _stamp_ns(msg: JointState) -> int:
    return stamp_ns(msg.header.stamp)


class StudyCollector:
    """A node that watches the graph, feeds a RunAssembler and declares divergence; the run
    ends at the scenario's end, at a divergence or at the simulator's plant fault."""

    def __init__(self, spec: StudySpec, limits: DivergenceLimits | None = None) -> None:
        self.timeline = spec.timeline
        self.joint_names = spec.model.joint_names
        self.assembler = RunAssembler(self.joint_names, spec.model.n_arms)
        self.limits = limits or DivergenceLimits()
        self.expected = int(round(spec.duration_s * spec.rate_hz))
        self.period_ns = period_ns_of(spec.rate_hz)
        self.node = Node("study_collector")
        self.last_stamp_ns = -1
        self.last_progress_wall = time.monotonic()
        #: Wall time (monotonic s) of the first state: the loop starts there.
        self.first_state_wall: float | None = None
        self._parts: dict[int, int] = {}
        self.complete = 0
        self.pub_events = self.node.create_publisher(String, topics.STUDY_EVENTS.name,
                                                     topics.STUDY_EVENTS.qos)
        # Keep-all readers: a sample the collector has not taken yet is never overwritten
        # (with keep-last, falling 100 samples behind lost samples and the run never
        # completed; the simulator's last state was then reported as a stall).
        def sub(msg_type, spec, callback) -> None:
            self.node.create_subscription(msg_type, spec.name, callback,
                                          topics.with_history(spec.qos, HistoryPolicy.KEEP_ALL))

        sub(JointState, topics.JOINT_STATES, self._on_state)
        sub(JointState, topics.EFFORT_COMMANDS, self._on_command)
        sub(JointState, topics.CONTROLLER_INTERNALS, self._on_internals)
        sub(JointState, topics.GROUND_TRUTH, self._on_truth)
        sub(topics.message_class(topics.FAULTS.ros_type), topics.FAULTS, self.assembler.add_fault)
        # The whole schedule in one message: /scenario/faults keeps only its last 100.
        sub(topics.message_class(topics.SCHEDULE.ros_type), topics.SCHEDULE,
            self.assembler.add_schedule)
        sub(String, topics.STUDY_EVENTS, lambda m: self.assembler.add_event(m.data))
        # Latched, so a recorder's bag knows the study's length even if it ends early.
        self.pub_events.publish(String(data=json.dumps(
            {"event": "started", "t_s": 0.0, "duration_s": self.timeline.duration_s})))

    def _on_state(self, msg: JointState) -> None:
        q, dq, _, stamp = joint_state_to_arrays(msg, self.joint_names)
        if stamp in self.assembler.states:
            return
        self.assembler.add_state(stamp, q, dq)
        self._count(stamp)
        self.last_stamp_ns = max(self.last_stamp_ns, stamp)
        self.last_progress_wall = time.monotonic()
        if self.first_state_wall is None:
            self.first_state_wall = self.last_progress_wall
        if self.assembler.stopped_at_s is None:  # the headless study stops testing there
            q_d = self.timeline.reference.evaluate(ns_to_s(stamp))[0]
            reason = lost_reason(q, dq, q_d, self.limits)
            if reason is not None:
                event = {"event": "diverged", "t_s": ns_to_s(stamp), "reason": reason}
                self.assembler.add_event(json.dumps(event))
                self.pub_events.publish(String(data=json.dumps(event)))

    def _on_command(self, msg: JointState) -> None:
        _, _, effort, stamp = joint_state_to_arrays(msg, self.joint_names, require=("effort",))
        if stamp not in self.assembler.commands:
            self.assembler.add_command(stamp, effort)
            self._count(stamp)

    def _on_internals(self, msg: JointState) -> None:
        stamp = _stamp_ns(msg)
        if stamp not in self.assembler.internals:
            self.assembler.add_internals(stamp, topics.unpack_signals(
                msg.name, msg.position, self.joint_names))
            self._count(stamp)

    def _count(self, stamp: int) -> None:
        """State, command, internals and truth of a stamp all in: one more complete sample."""
        seen = self._parts.get(stamp, 0) + 1
        self._parts[stamp] = seen
        if seen == SAMPLE_PARTS:
            self.complete += 1

    def _on_truth(self, msg: JointState) -> None:
        stamp = _stamp_ns(msg)
        if stamp not in self.assembler.truth:
            self.assembler.add_truth(stamp, topics.unpack_signals(
                msg.name, msg.position, self.joint_names))
            self._count(stamp)

    def received(self) -> str:
        """What arrived so far, per part of a sample (names what a stall is missing)."""
        a = self.assembler
        return (f"{self.complete} of {self.expected} samples complete; received "
                f"{len(a.states)} states, {len(a.commands)} commands, {len(a.internals)} "
                f"internals, {len(a.truth)} ground truths")

    @property
    def sim_time_s(self) -> float:
        return ns_to_s(max(self.last_stamp_ns, 0))

    def finished(self) -> bool:
        """The whole run is in: every sample up to the scenario's end, or up to where it
        stopped (a divergence or a plant fault ends it as in the headless study)."""
        stop_s = self.assembler.stopped_at_s
        if stop_s is not None:
            # Every period before the stop, counted from the stamps the simulator uses: a
            # plant fault comes on another topic than the states, possibly ahead of them.
            before = -(-int(round(stop_s * NS_PER_S)) // self.period_ns)
            return (all(self._parts.get(k * self.period_ns, 0) >= SAMPLE_PARTS
                        for k in range(before)) and self.schedule_complete())
        return self.complete >= self.expected and self.schedule_complete()

    @property
    def end_s(self) -> float:
        """Sim time the run ends at: the scenario's end or where it stopped."""
        stop_s = self.assembler.stopped_at_s
        return self.timeline.duration_s if stop_s is None else stop_s

    def schedule_complete(self) -> bool:
        """Every message of the scenario's fault schedule has arrived (phases need it)."""
        scheduled = self.assembler.fault_messages
        return bool(scheduled) and len({m.index for m in scheduled}) >= scheduled[0].count


def _spin_collector(wait: Callable[[], None], collector: StudyCollector,
                    progress: Callable[[float], None] | None, what: str,
                    alive: Callable[[], None] = lambda: None) -> None:
    """Run ``wait`` (one round of taking messages) until the collector has the whole run;
    ``alive()`` raises when a node is gone (node_exit_error).

    Raises:
        GraphStudyError: no state came, or no new one for STALL_TIMEOUT_S.
    """
    started = time.monotonic()
    last_report = -1.0
    while not collector.finished():
        wait()
        now = time.monotonic()
        alive()
        if collector.last_stamp_ns < 0 and now - started > STARTUP_TIMEOUT_S:
            raise GraphStudyError(f"{what}: no joint state within {STARTUP_TIMEOUT_S:g} s; "
                                  "is the simulator running on this domain?")
        if collector.last_stamp_ns >= 0 and now - collector.last_progress_wall > STALL_TIMEOUT_S:
            raise GraphStudyError(f"{what}: the graph stopped at t = {collector.sim_time_s:.2f}"
                                  f" s (no new state for {STALL_TIMEOUT_S:g} s; "
                                  f"{collector.received()})")
        if progress is not None and collector.sim_time_s - last_report >= 0.5:
            last_report = collector.sim_time_s
            progress(collector.sim_time_s)
    if progress is not None:
        progress(collector.end_s)


def _start_recorder(bag_dir: Path | None):
    if bag_dir is None:
        return None
    from dualarm_msgs_util.bag import Recorder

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
            _spin_collector(wait, collector, progress, f"in-process study ({law})")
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

            _spin_collector(wait, collector, progress, f"study ({law})", alive)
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
