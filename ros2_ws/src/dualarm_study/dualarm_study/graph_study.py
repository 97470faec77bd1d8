"""The study over the real node graph, in lockstep: scenario, controller and simulator
nodes (in this process or each in its own), observed by a collector node.

The collector rebuilds the run from the topics (analysis.assemble) and applies the
headless runner's divergence test to every state, so a graph run and a headless
run of the same configuration produce the same metrics.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import HistoryPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dualarm_msgs_util import topics
from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    DEFAULT_DESCRIPTION_FILE,
    DEFAULT_SCENARIO_FILE,
    resolve_path,
)
from dualarm_msgs_util.domains import STUDY_DOMAINS, claim_domain_id
from dualarm_msgs_util.graph_guard import check_domain_free
from dualarm_msgs_util.joint_io import joint_state_to_arrays
from dualarm_msgs_util.node_main import localhost_discovery, supervised_env, take_all
from dualarm_msgs_util.stamps import NS_PER_S, ns_to_s, period_ns_of, stamp_ns
from dualarm_sim.model import build_model, load_description
from dualarm_sim.scenario import load_timeline

from .analysis.assemble import RunAssembler
from .closed_loop import DivergenceLimits, lost_reason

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


class GraphStudyError(RuntimeError):
    """The graph did not come up or stopped answering; the message says which part."""


@dataclass(frozen=True)
class GraphStudyConfig:
    law: str
    scenario_file: str
    description_file: str = DEFAULT_DESCRIPTION_FILE
    controller_file: str = DEFAULT_CONTROLLER_FILE
    gain_set: str = ""
    direction_mode: str = ""
    rate_hz: float = 100.0
    #: Readers of /joint_states the simulator waits for before its first state:
    #: controller and collector (plus a recorder when there is one).
    state_subscribers: int = 2

    def node_parameters(self) -> dict[str, dict]:
        common = {"description_file": self.description_file}
        return {
            "scenario": {**common, "scenario_file": self.scenario_file, "use_sim_time": True},
            "controller": {**common, "scenario_file": self.scenario_file, "law": self.law,
                           "controller_file": self.controller_file,
                           "gain_set": self.gain_set,
                           "direction_mode": self.direction_mode,
                           # Lockstep runs on the named, stamped commands alone.
                           "publish_ros2_control": False,
                           # Answer only once simulator and observers all hear it: a
                           # command sent before a reader matched is lost for that reader.
                           "min_command_subscribers": self.state_subscribers},
            "simulator": {**common, "scenario_file": self.scenario_file, "mode": "lockstep",
                          "rate_hz": self.rate_hz, "wait_for_scenario": True,
                          "stop_after_s": self.duration_s(),
                          "min_state_subscribers": self.state_subscribers},
        }

    def duration_s(self) -> float:
        return self._timeline().duration_s

    def _timeline(self):
        desc = load_description(self.description_file)
        arms = build_model(desc)
        return load_timeline(self.scenario_file, arms.joint_names, desc.arm_names)


def _stamp_ns(msg: JointState) -> int:
    return stamp_ns(msg.header.stamp)


class StudyCollector:
    """A node that watches the graph, feeds a RunAssembler and declares divergence; the run
    ends at the scenario's end, at a divergence or at the simulator's plant fault."""

    def __init__(self, config: GraphStudyConfig,
                 limits: DivergenceLimits | None = None) -> None:
        desc = load_description(config.description_file)
        arms = build_model(desc)
        self.timeline = load_timeline(config.scenario_file, arms.joint_names, desc.arm_names)
        self.joint_names = arms.joint_names
        self.assembler = RunAssembler(self.joint_names, arms.n_arms)
        self.limits = limits or DivergenceLimits()
        self.expected = int(round(self.timeline.duration_s * config.rate_hz))
        self.period_ns = period_ns_of(config.rate_hz)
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
                    alive: Callable[[], str | None] = lambda: None) -> None:
    """Run ``wait`` (one round of taking messages) until the collector has the whole run."""
    started = time.monotonic()
    last_report = -1.0
    while not collector.finished():
        wait()
        now = time.monotonic()
        problem = alive()
        if problem:
            raise GraphStudyError(problem)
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


def run_in_process(config: GraphStudyConfig, domain_id: int,
                   progress: Callable[[float], None] | None = None,
                   bag_dir: Path | None = None) -> StudyCollector:
    """All nodes and the collector on one executor in this process (the integration path)."""
    from dualarm_controller import controller_node
    from dualarm_sim import scenario_node, simulator_node

    localhost_discovery()
    rclpy.init(args=[], domain_id=domain_id)
    executor = EventsExecutor()
    recorder = None
    try:
        config = _with_subscribers(config, bag_dir)
        params = config.node_parameters()
        collector = StudyCollector(config)
        executor.add_node(collector.node)
        recorder = _start_recorder(bag_dir)
        if recorder is not None:
            executor.add_node(recorder.node)
        for node_class, name in ((scenario_node.ScenarioNode, "scenario"),
                                 (controller_node.ControllerNode, "controller"),
                                 (simulator_node.SimulatorNode, "simulator")):
            executor.add_node(node_class(parameter_overrides=overrides(params[name])))
        _spin_collector(lambda: executor.spin_once(0.05), collector, progress,
                        f"in-process study ({config.law})")
        _drain(lambda: executor.spin_once(0.05), recorder, collector)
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


def _with_subscribers(config: GraphStudyConfig, bag_dir: Path | None) -> GraphStudyConfig:
    return GraphStudyConfig(**{**config.__dict__,
                               "state_subscribers": 3 if bag_dir is not None else 2})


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
    """A node's parameters as rclpy overrides ('' keeps the node's default)."""
    return [Parameter(k, value=v) for k, v in parameters.items() if v != ""]


def ros_args(parameters: dict) -> list[str]:
    args = ["--ros-args"]
    for key, value in parameters.items():
        if value == "":
            continue  # the node's default; rcl cannot parse an empty `-p name:=`
        text = json.dumps(value) if not isinstance(value, str) else value
        if isinstance(value, bool):
            text = "true" if value else "false"
        args += ["-p", f"{key}:={text}"]
    return args


def spawn_nodes(params: dict[str, dict], domain_id: int | None,
                log_dir: Path | None = None) -> list[tuple[str, subprocess.Popen]]:
    """Start the graph's node processes with ``params`` (node name -> parameters).

    Each is supervised: it stops by itself if this process dies, even by SIGKILL.
    Output goes to ``log_dir/<node>.log``, else to our own stderr.
    """
    localhost_discovery()
    env = supervised_env(dict(os.environ))
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    procs = []
    for name, module, script in NODE_PROCESSES:
        cmd = _executable(module, script) + ros_args(params[name])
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


def run_multi_process(config: GraphStudyConfig, domain_id: int,
                      progress: Callable[[float], None] | None = None,
                      log_dir: Path | None = None,
                      bag_dir: Path | None = None) -> StudyCollector:
    """Each node in its own process (through its entry point); collector and recorder here."""
    localhost_discovery()
    rclpy.init(args=[], domain_id=domain_id)
    procs: list[tuple[str, subprocess.Popen]] = []
    recorder = None
    observers: list[Node] = []
    try:
        config = _with_subscribers(config, bag_dir)
        collector = StudyCollector(config)
        observers.append(collector.node)
        recorder = _start_recorder(bag_dir)
        if recorder is not None:
            observers.append(recorder.node)
        # Collector and recorder only listen: they take whole batches without an executor.
        wait = _observer(observers)
        procs = spawn_nodes(config.node_parameters(), domain_id, log_dir)

        def alive() -> str | None:
            for name, proc in procs:
                code = proc.poll()
                if code is not None:
                    hint = f" (see {log_dir / (name + '.log')})" if log_dir else ""
                    return f"the {name} node exited with status {code}{hint}"
            return None

        _spin_collector(wait, collector, progress, f"study ({config.law})", alive)
        _drain(wait, recorder, collector)
        return collector
    finally:
        stop_processes(procs)
        if recorder is not None:
            recorder.close()
        _destroy_nodes(observers)
        rclpy.try_shutdown()


def default_domain_id() -> int:
    """ROS_DOMAIN_ID if set, else a free id of the studies' range, claimed with a lock file
    for the life of this process so that studies side by side never cross."""
    env = os.environ.get("ROS_DOMAIN_ID")
    if env:
        return int(env)
    return claim_domain_id(STUDY_DOMAINS)[0]


def config_for(law: str, scenario: str | None, description: str | None,
               controller: str | None, gain_set: str | None) -> GraphStudyConfig:
    return GraphStudyConfig(
        law=law,
        scenario_file=str(resolve_path(scenario or DEFAULT_SCENARIO_FILE)),
        description_file=str(resolve_path(description or DEFAULT_DESCRIPTION_FILE)),
        controller_file=str(resolve_path(controller or DEFAULT_CONTROLLER_FILE)),
        gain_set=gain_set or "",
    )


def graph_study(
    controllers: Sequence[str],
    out_dir: str | os.PathLike[str],
    scenario: str | None = None,
    description: str | None = None,
    controller_config: str | None = None,
    gain_set: str | None = None,
    progress: Callable[[str, float, float], None] | None = None,
    domain_id: int | None = None,
    in_process: bool = False,
    figures: bool = True,
    record: bool = True,
    direction_mode: str | None = None,
) -> dict:
    """`dualarm study` over the graph: one lockstep run per controller, then the same
    outputs as the headless study (metrics.json, report.md, figures)."""
    from dualarm_controller.gains import load_controller_config
    from dualarm_controller.laws import LAWS

    from .analysis.figures import write_figures
    from .analysis.metrics import run_metrics
    from .analysis.output_dir import prepare_output_dir
    from .experiment import load_setup, study_meta, write_outputs

    for name in controllers:
        if name not in LAWS:
            raise ValueError(f"unknown controller '{name}' (known: {', '.join(LAWS)})")
    out = prepare_output_dir(out_dir)
    domain = default_domain_id() if domain_id is None else domain_id
    localhost_discovery()
    check_domain_free(domain)
    setup = load_setup(scenario, description)
    arms = build_model(setup.description)
    metrics: dict = {}
    samples: dict = {}
    phases = None
    started = time.perf_counter()
    config = None
    for name in controllers:
        config = load_controller_config(controller_config, arms.n_arms, arms.n_joints,
                                        gain_set=gain_set, law=name,
                                        direction_mode=direction_mode)
        study = config_for(name, scenario, description, controller_config, gain_set)
        study = GraphStudyConfig(**{**study.__dict__, "rate_hz": config.rate_hz,
                                    "direction_mode": direction_mode or ""})
        tick = None
        if progress is not None:
            def tick(t: float, _name: str = name) -> None:
                progress(_name, t, setup.timeline.duration_s)
        bag_dir = out / "bags" / name if record else None
        if bag_dir is not None:
            bag_dir.parent.mkdir(parents=True, exist_ok=True)
            if bag_dir.exists():
                raise FileExistsError(f"{bag_dir}: a bag is already there; choose another --out")
        t0 = time.perf_counter()
        if in_process:
            collector = run_in_process(study, domain, tick, bag_dir)
        else:
            log_dir = out / "logs" / name
            log_dir.mkdir(parents=True, exist_ok=True)
            collector = run_multi_process(study, domain, tick, log_dir, bag_dir)
        wall = time.perf_counter() - t0
        # In the loop: from the first state to the last sample (start-up excluded).
        loop_s = (collector.last_progress_wall - collector.first_state_wall
                  if collector.first_state_wall is not None else wall)
        run = collector.assembler.samples()
        phases = collector.assembler.phases(setup.timeline.duration_s)
        result = run_metrics(run, phases)
        result["divergence_reason"] = collector.assembler.divergence_reason
        result["wall_time_s"] = wall
        simulated = len(run.t_s) / config.rate_hz
        result["realtime_factor"] = simulated / loop_s if loop_s > 0 else None
        result["loop_wall_time_s"] = loop_s
        if bag_dir is not None:
            result["bag"] = str(bag_dir)
        metrics[name] = result
        samples[name] = run
    assert config is not None and phases is not None
    metrics["meta"] = study_meta(setup, config, time.perf_counter() - started, controllers)
    metrics["meta"]["graph"] = {"rclpy": _rclpy_version(),
                                "rmw": rclpy.get_rmw_implementation_identifier(),
                                "domain_id": domain,
                                "processes": "in-process" if in_process else "one per node"}
    write_outputs(metrics, out)
    if figures:
        write_figures(samples, phases, out)
    return metrics


def _rclpy_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    for dist in ("ros-jazzy-rclpy", "ros-rclpy"):
        try:
            return version(dist)
        except PackageNotFoundError:
            continue
    return "system"
