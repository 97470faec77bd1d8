"""One recorded run back as the arrays the metrics take, from the topic contract alone.

Decoded messages go through analysis.assemble.RunAssembler, the live study's own
collector: samples are the stamps with a /joint_states sample, the /effort_commands
answering it and the /controller/internals of that step (before a divergence); the
true lumped disturbance is true_accel - nominal_accel at the same stamp. Phases come
from the scenario's fault schedule on /scenario/faults and /scenario/schedule (the last
one ends at the `duration_s` of a /study/events "started" event, else one period after
the last state), the law and joints from the latched /controller/info (the bag folder's name
when there is none), divergence from /study/events.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dualarm_msgs_util import topics as tp
from dualarm_msgs_util.bag import BagContents, BagError, decode, read_bag
from dualarm_msgs_util.config import ConfigError
from dualarm_msgs_util.joint_io import JointNameError, joint_state_to_arrays
from dualarm_msgs_util.stamps import NS_PER_S

from .assemble import RunAssembler
from .metrics import PhaseSpan, RunSamples


@dataclass(frozen=True)
class BagRun:
    """A run read from a bag: metrics input plus what the graph said about it."""

    path: Path
    name: str
    samples: RunSamples
    phases: list[PhaseSpan]
    info: dict = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
    divergence_reason: str | None = None


def _texts(contents: BagContents, spec: tp.TopicSpec) -> list[str]:
    """The JSON texts of a std_msgs/String topic (BagError naming the topic if not JSON)."""
    out = []
    for _, data in contents.of(spec.name):
        text = decode(data, spec.ros_type).data
        try:
            value = json.loads(text)
        except json.JSONDecodeError as exc:
            raise BagError(f"{contents.path}: {spec.name}: not JSON ({exc.msg})") from None
        if not isinstance(value, dict):
            raise BagError(f"{contents.path}: {spec.name}: expected a JSON object")
        out.append(text)
    return out


def _stamp_ns(msg: Any) -> int:
    return int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)


def _add_faults(assembler: RunAssembler, contents: BagContents, info: dict) -> None:
    """The fault schedule into `assembler` (from /scenario/faults and, in bags that have
    it, /scenario/schedule); the arms from it unless /controller/info says.

    Raises:
        BagError: a topic holds another type (a bag from before typed faults) or a
            malformed message (naming its field).
    """
    readers = ((tp.FAULTS, assembler.add_fault), (tp.SCHEDULE, assembler.add_schedule))
    for spec, _ in readers:
        topic = contents.topics.get(spec.name)
        if topic is not None and topic.ros_type != spec.ros_type:
            raise BagError(f"{contents.path}: {spec.name}: recorded as {topic.ros_type}, "
                           f"expected {spec.ros_type}")
    try:
        for spec, add in readers:
            for _, data in contents.of(spec.name):
                add(decode(data, spec.ros_type))
    except ConfigError as exc:
        raise BagError(f"{contents.path}: {exc}") from None
    named = [len(p.arms) for p in assembler.fault_messages if p.arms]
    assembler.n_arms = int(info.get("n_arms", named[0] if named else 1))


def load_run(path: str | os.PathLike[str], name: str | None = None) -> BagRun:
    """Read one controller's run from a bag (BagError naming the file when it cannot: no
    states, commands or internals, no complete sample, no phase in the fault schedule).

    Decoded messages feed the same RunAssembler the live graph study uses, so a run
    read back from a bag gives the arrays (and metrics) the study computed live.
    """
    contents = read_bag(path)
    for spec in (tp.JOINT_STATES, tp.EFFORT_COMMANDS, tp.CONTROLLER_INTERNALS):
        if spec.name not in contents.topics or not contents.topics[spec.name].count:
            raise BagError(f"{contents.path}: no {spec.name} messages; cannot compute metrics")
    infos = [json.loads(t) for t in _texts(contents, tp.CONTROLLER_INFO)]
    info = infos[-1] if infos else {}
    events = _texts(contents, tp.STUDY_EVENTS)
    js_type = tp.JOINT_STATES.ros_type
    first_state = decode(contents.of(tp.JOINT_STATES.name)[0][1], js_type)
    joints = [str(j) for j in (info.get("joints") or first_state.name)]
    assembler = RunAssembler(joints, 1)
    _add_faults(assembler, contents, info)
    for text in events:
        assembler.add_event(text)
    try:
        for topic, _, data in contents.messages:
            if topic == tp.JOINT_STATES.name:
                q, dq, _, stamp = joint_state_to_arrays(decode(data, js_type), joints)
                assembler.states.setdefault(stamp, (q, dq))
            elif topic == tp.EFFORT_COMMANDS.name:
                _, _, effort, stamp = joint_state_to_arrays(decode(data, js_type), joints,
                                                            require=("effort",))
                assembler.commands.setdefault(stamp, effort)
            elif topic in (tp.CONTROLLER_INTERNALS.name, tp.GROUND_TRUTH.name):
                msg = decode(data, js_type)
                rows = assembler.internals if topic == tp.CONTROLLER_INTERNALS.name \
                    else assembler.truth
                rows.setdefault(_stamp_ns(msg), tp.unpack_signals(list(msg.name), msg.position,
                                                                  joints))
    except JointNameError as exc:
        raise BagError(f"{contents.path}: {topic}: {exc}") from None
    stamps = assembler.complete_stamps()
    if not stamps:
        raise BagError(f"{contents.path}: no stamp has a state, its command and the "
                       "controller's internals")
    samples = assembler.samples()
    if np.all(np.isnan(samples.q_d_rad)):
        raise BagError(f"{contents.path}: {tp.CONTROLLER_INTERNALS.name} has no q_d")
    period_ns = int(np.median(np.diff(stamps))) if len(stamps) > 1 else 0
    parsed = [json.loads(t) for t in events]
    durations = [float(ev["duration_s"]) for ev in parsed if "duration_s" in ev]
    last = max(assembler.states)
    t_end = durations[-1] if durations else (last + period_ns) / NS_PER_S
    phases = assembler.phases(t_end)
    if not phases:  # the report would be an empty table
        what = "messages" if not assembler.fault_messages else "named phase"
        raise BagError(f"{contents.path}: no {tp.FAULTS.name} {what} (the scenario's "
                       "schedule); cannot split the run into phases")
    run_name = name or str(info.get("law") or contents.path.name)
    return BagRun(contents.path, run_name, samples, phases, info, parsed,
                  assembler.divergence_reason)


def report_from_bags(paths: Sequence[str | os.PathLike[str]], out_dir: str | os.PathLike[str],
                     figures: bool = True) -> dict:
    """metrics.json, report.md and the figures of the study, from bags alone.

    One bag per controller run; names are the recorded laws (the bag folder's name
    when two bags record the same law). Same schema as the headless study.
    """
    from .figures import write_figures  # matplotlib only when a report is made
    from .metrics import metrics_json_text, run_metrics
    from .output_dir import prepare_output_dir
    from .report import markdown_report

    if not paths:
        raise ValueError("give at least one bag")
    out = prepare_output_dir(out_dir)
    runs = [load_run(p) for p in paths]
    names = [r.name for r in runs]
    if len(set(names)) != len(names):
        runs = [BagRun(r.path, f"{r.name}:{r.path.name}" if names.count(r.name) > 1 else
                       r.name, r.samples, r.phases, r.info, r.events, r.divergence_reason)
                for r in runs]
    metrics: dict = {}
    for run in runs:
        metrics[run.name] = run_metrics(run.samples, run.phases)
        metrics[run.name]["divergence_reason"] = run.divergence_reason
        metrics[run.name]["bag"] = str(run.path)
    first = runs[0].info
    metrics["meta"] = {
        "source": "bags",
        "bags": [str(r.path) for r in runs],
        "scenario": first.get("scenario", "from bags"),
        "controllers": [r.name for r in runs],
        "gain_set": first.get("gain_set") or "?",
        "rate_hz": first.get("rate_hz", "?"),
        "joint_names": list(runs[0].samples.joint_names),
        "phases": [p.name for p in runs[0].phases],
    }
    (out / "metrics.json").write_text(metrics_json_text(metrics))
    (out / "report.md").write_text(markdown_report(metrics, title="dualarm report from bags"))
    if figures:
        write_figures({r.name: r.samples for r in runs}, runs[0].phases, out)
    return metrics
