"""A headless run as a bag: the study writing what a recorder on the node graph would.

The graph's messages for one run of the headless study (RunSamples), as the nodes
publish them and with the timestamps the recorder gives them, so that a bag of a
headless run reads back (analysis.from_bag) as the run itself. Tests use it to check
the bag contract and the metrics from bags without starting the graph.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dualarm_controller.controller import REFERENCE_SIGNAL
from dualarm_controller.info import controller_info
from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import rosbags_message, typestore
from dualarm_msgs_util.bag_options import DEFAULT_STORAGE
from dualarm_msgs_util.bag_writer import write_messages
from dualarm_msgs_util.stamps import NS_PER_S, period_ns_of
from dualarm_sim.fault_messages import schedule_messages

from ..spec import StudySpec
from .metrics import RunSamples


def _joint_state(names: Sequence[str], stamp_ns: int, position: Any = (), velocity: Any = (),
                 effort: Any = ()) -> bytes:
    store = typestore()
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    time_t = store.types["builtin_interfaces/msg/Time"]
    header = store.types["std_msgs/msg/Header"](stamp=time_t(sec=sec, nanosec=nsec),
                                                frame_id="")
    msg = store.types["sensor_msgs/msg/JointState"](
        header=header, name=list(names),
        position=np.asarray(position, dtype=np.float64).reshape(-1),
        velocity=np.asarray(velocity, dtype=np.float64).reshape(-1),
        effort=np.asarray(effort, dtype=np.float64).reshape(-1))
    return bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))


def _string(text: str) -> bytes:
    store = typestore()
    return bytes(store.serialize_cdr(store.types["std_msgs/msg/String"](data=text),
                                     "std_msgs/msg/String"))


def _clock(stamp_ns: int) -> bytes:
    store = typestore()
    sec, nsec = divmod(int(stamp_ns), NS_PER_S)
    msg = store.types["rosgraph_msgs/msg/Clock"](
        clock=store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec))
    return bytes(store.serialize_cdr(msg, "rosgraph_msgs/msg/Clock"))


def study_log_messages(log: RunSamples, spec: StudySpec,
                       fault_messages: Sequence[Any] | None = None
                       ) -> list[tuple[tp.TopicSpec, int, bytes]]:
    """The graph's messages for a headless run of `spec` (HeadlessRunner.run(spec,
    log.law)), as the nodes publish them.

    Per control step k at stamp t_k = k * period (the law's rate): /clock, /joint_states
    (q, dq, effort = the command held from step k-1, zeros at k = 0, as the simulator
    reports it), /effort_commands (the command answering t_k), /controller/internals (the
    law's internals plus q_d), /simulator/ground_truth (true_accel = true disturbance +
    nominal_accel, direction_gain). Up front: the fault schedule (`fault_messages`, rclpy
    ParameterEvents; by default the spec's timeline as
    dualarm_sim.fault_messages.schedule_messages), /controller/info as the controller
    node latches it (dualarm_controller.info) and a /study/events "started" event
    carrying the scenario's length (so phases after a divergence keep their planned end);
    a diverged run ends with a "diverged" event, a plant fault with a "plant_fault" event,
    and joint-limit hits are "joint_limit" events.
    """
    config = spec.law_config(log.law)
    period_ns = period_ns_of(config.rate_hz)
    if fault_messages is None:
        fault_messages = schedule_messages(spec.timeline, spec.model.joint_names,
                                           spec.description.arm_names)
    joints = list(log.joint_names)
    nv = len(joints)
    steps = len(log.t_s)
    internals = dict(log.internals)
    internals[REFERENCE_SIGNAL] = log.q_d_rad
    nominal = internals.get("nominal_accel")
    out: list[tuple[tp.TopicSpec, int, bytes]] = [
        (tp.FAULTS, 0, bytes(typestore().serialize_cdr(
            rosbags_message(msg, tp.FAULTS.ros_type), tp.FAULTS.ros_type)))
        for msg in fault_messages]
    out.append((tp.CONTROLLER_INFO, 0, _string(json.dumps(controller_info(config,
                                                                          spec.model)))))
    out.append((tp.STUDY_EVENTS, 0, _string(tp.study_event_json("started", 0.0,
                                                             duration_s=spec.duration_s))))
    held = np.zeros(nv)
    for k in range(steps):
        t_ns = k * period_ns
        out.append((tp.CLOCK, t_ns, _clock(t_ns)))
        out.append((tp.JOINT_STATES, t_ns, _joint_state(joints, t_ns, log.q_rad[k],
                                                        log.dq_rad_s[k], held)))
        names, values = tp.pack_signals({s: v[k] for s, v in internals.items()}, joints)
        out.append((tp.CONTROLLER_INTERNALS, t_ns, _joint_state(names, t_ns, values)))
        out.append((tp.EFFORT_COMMANDS, t_ns, _joint_state(joints, t_ns,
                                                           effort=log.torque_nm[k])))
        truth = {"direction_gain": log.direction_gain[k]}
        if nominal is not None:
            truth["true_accel"] = log.true_disturbance[k] + nominal[k]
        names, values = tp.pack_signals(truth, joints)
        out.append((tp.GROUND_TRUTH, t_ns, _joint_state(names, t_ns, values)))
        held = log.torque_nm[k]
    if log.diverged_at_s is not None:
        t_ns = int(round(log.diverged_at_s * NS_PER_S))
        out.append((tp.STUDY_EVENTS, t_ns, _string(tp.study_event_json(
            "diverged", log.diverged_at_s, reason=log.divergence_reason or "diverged"))))
    if log.plant_fault is not None:
        t_s = log.plant_fault["t_s"]
        out.append((tp.STUDY_EVENTS, int(round(t_s * NS_PER_S)), _string(tp.study_event_json(
            "plant_fault", t_s, reason=log.plant_fault["reason"] or "plant fault"))))
    # The simulator announces limit hits as they come; here the run's totals, at its end.
    end_ns = (steps - 1) * period_ns if steps else 0
    for kind, joints_hit in (log.joint_limit_hits or {}).items():
        for joint, count in joints_hit.items():
            if count:
                out.append((tp.STUDY_EVENTS, end_ns, _string(tp.study_event_json(
                    "joint_limit", end_ns / NS_PER_S, joint=joint, kind=kind,
                    count=int(count)))))
    return out


def write_study_log_bag(path: str | os.PathLike[str], log: RunSamples, spec: StudySpec,
                        storage: str = DEFAULT_STORAGE) -> Path:
    """A bag of a headless run of `spec` exactly as a recorder on the node graph would
    write it."""
    return write_messages(path, study_log_messages(log, spec), storage)
