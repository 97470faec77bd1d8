"""The study's collector: a node that watches the lockstep graph, rebuilds the run from
the topics (analysis.assemble) and applies the headless runner's divergence test to
every state, and the loop that spins it until the whole run is in."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping

import numpy as np
from rclpy.node import Node
from rclpy.qos import HistoryPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from dualarm_msgs_util import topics
from dualarm_msgs_util.errors import GraphError
from dualarm_msgs_util.joint_io import joint_state_to_arrays
from dualarm_msgs_util.stamps import NS_PER_S, ns_to_s, period_ns_of, stamp_ns

from .analysis.assemble import RunAssembler
from .closed_loop import lost_reason
from .spec import StudySpec

STARTUP_TIMEOUT_S = 60.0
#: A lockstep step that takes longer than this (wall) means a node died or hung.
STALL_TIMEOUT_S = 20.0
#: Messages that make one sample: state, command, controller internals, ground truth.
SAMPLE_PARTS = 4


class GraphStudyError(GraphError):
    """The graph did not come up or stopped answering, or one of its nodes refused to run
    (its one line is in the message); the message says which part."""



def _stamp_ns(msg: JointState) -> int:
    return stamp_ns(msg.header.stamp)


class StudyCollector:
    """A node that watches the graph, feeds a RunAssembler and declares divergence; the run
    ends at the scenario's end, at a divergence or at the simulator's plant fault."""

    def __init__(self, spec: StudySpec) -> None:
        self.timeline = spec.timeline
        self.joint_names = spec.model.joint_names
        self.assembler = RunAssembler(self.joint_names, spec.model.n_arms)
        self.limits = spec.limits  # the headless runner's test, from the same spec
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
        self._take_signals(msg, self.assembler.internals, self.assembler.add_internals)

    def _count(self, stamp: int) -> None:
        """State, command, internals and truth of a stamp all in: one more complete sample."""
        seen = self._parts.get(stamp, 0) + 1
        self._parts[stamp] = seen
        if seen == SAMPLE_PARTS:
            self.complete += 1

    def _on_truth(self, msg: JointState) -> None:
        self._take_signals(msg, self.assembler.truth, self.assembler.add_truth)

    def _take_signals(self, msg: JointState, taken: Mapping[int, object],
                      add: Callable[[int, dict[str, np.ndarray]], None]) -> None:
        """A message of packed signals (the law's internals, the simulator's truth), taken
        once per stamp: a re-sent one is neither stored nor counted again."""
        stamp = _stamp_ns(msg)
        if stamp not in taken:
            add(stamp, topics.unpack_signals(msg.name, msg.position, self.joint_names))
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


def spin_collector(wait: Callable[[], None], collector: StudyCollector,
                    progress: Callable[[float], None] | None, what: str,
                    alive: Callable[[], None] = lambda: None) -> None:
    """Run ``wait`` (one round of taking messages) until the collector has the whole run;
    ``alive()`` raises when a node is gone (node_processes.node_exit_error).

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
