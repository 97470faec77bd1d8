"""Fault messages on the wire: typed ParameterEvents named as /scenario's parameters, the
schedule decoded back to the timeline's own states, and every bad message refused with the
field named."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterEvent, ParameterType, ParameterValue

from dualarm_msgs_util.bag import decode as decode_cdr
from dualarm_msgs_util.bag import rosbags_message, typestore
from dualarm_msgs_util.config import ConfigError
from dualarm_msgs_util.stamps import MAX_STAMP_NS, NS_PER_S, stamp_ns
from dualarm_sim import faults
from dualarm_sim.fault_messages import encode, schedule_message, schedule_messages
from dualarm_sim.faults import (
    MAX_SCHEDULE_MESSAGES,
    ONSET_NS,
    REFUSAL_KINDS,
    FaultMessageError,
    decode,
    decode_schedule,
    schedule_phase,
    schedule_phases,
    schedule_phases_of,
)
from dualarm_sim.scenario import FaultState, healthy_faults, load_timeline, schedule_events

from ..conftest import CONFIG

JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
ARMS = ["arm1", "arm2"]
FAULT_TYPE = "rcl_interfaces/msg/ParameterEvent"


def _same(a: FaultState, b: FaultState) -> bool:
    return all(np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True)
               for k in FaultState.__dataclass_fields__)


def _double(name: str, value: float) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                                     double_value=value))


def test_the_schedule_decodes_to_the_timelines_states_at_their_onsets():
    timeline = load_timeline(CONFIG / "study_paper.yaml", JOINTS, ARMS)
    events = schedule_events(timeline)
    messages = schedule_messages(timeline, JOINTS, ARMS)
    assert [type(m) for m in messages] == [ParameterEvent] * len(events)
    for i, (msg, (onset_s, phase, state)) in enumerate(zip(messages, events, strict=True)):
        assert stamp_ns(msg.stamp) == round(onset_s * NS_PER_S)  # the onset, in the stamp
        assert msg.node == "/scenario" and not msg.changed_parameters
        fault = decode(msg, healthy_faults(6, 2), JOINTS, ARMS)
        assert (fault.onset_s, fault.phase, fault.index, fault.count) == (
            onset_s, phase, i, len(events))
        assert fault.complete and _same(fault.state, state)
    names = {p.name for p in messages[0].new_parameters}
    assert {"direction.arm1_joint1", "friction.arm2_joint3.epsilon_rad_s",
            "wrench.arm2.force_n", "wrench.arm1.torque_nm", "schedule.phase"} <= names


def test_a_partial_message_builds_on_the_state_at_its_onset():
    asked: list[float] = []
    before = healthy_faults(6, 2)
    before.direction_gain[0] = -1.0

    def state_at(onset_s: float) -> FaultState:
        asked.append(onset_s)
        return before

    msg = encode(2.5, {"mass_scale.arm2": 1.5}, complete=False, source="/scenario")
    assert msg.changed_parameters and not msg.new_parameters
    fault = decode(msg, state_at, JOINTS, ARMS)
    assert asked == [2.5] and not fault.complete and fault.index is None
    assert fault.state.direction_gain[0] == -1.0 and fault.state.mass_scale[1] == 1.5


def _with(params: list[Parameter], **fields) -> ParameterEvent:
    msg = ParameterEvent(node="/hostile", changed_parameters=params)
    for key, value in fields.items():
        setattr(msg, key, value)
    return msg


def _array(name: str, values: list[float]) -> Parameter:
    return Parameter(name=name, value=ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values))


def _integer(name: str, value: int) -> Parameter:
    return Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_INTEGER,
                                                     integer_value=value))


@pytest.mark.parametrize("msg, field, why", [
    (_with([_double("direction.arm1_joint1", math.nan)]), "direction.arm1_joint1", "finite"),
    (_with([_double("direction.arm1_joint1", 0.0)]), "direction.arm1_joint1", "uncontrollable"),
    (_with([_double("direction.arm1_joint1", -1e-300)]), "direction.arm1_joint1",
     "below 0.01: the joint is practically uncontrollable"),
    (_with([_double("direction.arm3_joint1", -1.0)]), "direction.arm3_joint1", "unknown joint"),
    (_with([_double("friction.arm1_joint2.coulomb_nm", -0.1)]),
     "friction.arm1_joint2.coulomb_nm", ">= 0"),
    (_with([_array("wrench.arm2.force_n", [0.0, 0.0, 2000.0])]), "wrench.arm2.force_n",
     "beyond 1000 N"),
    (_with([_array("wrench.arm2.force_n", [0.0, 0.0])]), "wrench.arm2.force_n", "3 numbers"),
    (_with([_double("mass_scale.arm3", 1.0)]), "mass_scale.arm3", "unknown arm"),
    (_with([_integer("direction.arm1_joint1", -1)]), "direction.arm1_joint1",
     "expected a double, got an integer"),
    (_with([_double("wrench.arm1.force_n", 1.0)]), "wrench.arm1.force_n",
     "expected a double array, got a double"),
    (_with([_double("gain.arm1_joint1", 1.0)]), "gain.arm1_joint1", "unknown fault parameter"),
    (_with([_double("direction", 1.0)]), "direction", "unknown fault parameter"),
    (_with([_double("direction.arm1_joint1", -1.0), _double("direction.arm1_joint1", 1.0)]),
     "direction.arm1_joint1", "named twice"),
    (_with([]), "/scenario/faults", "no parameters"),
    (_with([_double("direction.arm1_joint1", -1.0)],
           deleted_parameters=[_double("direction.arm1_joint2", 1.0)]),
     "deleted_parameters", "never deleted"),
    (_with([_double("direction.arm1_joint1", -1.0)],
           new_parameters=[_double("direction.arm1_joint2", -1.0)]), "/scenario/faults",
     "send one of them"),
    (_with([_integer("schedule.index", 4), _integer("schedule.count", 4)]), "schedule.index",
     "0 <= index < count"),
    (_with([_integer("schedule.index", 0)]), "schedule.count", "go together"),
    (_with([_integer("schedule.index", 0),
            _integer("schedule.count", MAX_SCHEDULE_MESSAGES + 1)]), "schedule.count",
     f"at most {MAX_SCHEDULE_MESSAGES}"),
])
def test_a_bad_message_is_refused_with_the_field_named(msg, field, why):
    with pytest.raises(ConfigError) as caught:
        decode(msg, healthy_faults(6, 2), JOINTS, ARMS)
    text = str(caught.value)
    assert text.startswith("/scenario/faults") and field in text and why in text, text


def _stamped(msg: ParameterEvent, sec: int) -> ParameterEvent:
    msg.stamp.sec = sec
    return msg


@pytest.mark.parametrize("msg, kind", [
    (_stamped(_with([_double("direction.arm1_joint1", -1.0)]), -1), "stamp"),
    (_with([]), "shape"),
    (_with([_double("direction.arm1_joint1", -1.0), _double("direction.arm1_joint1", 1.0)]),
     "shape"),
    (_with([_array("wrench.arm2.force_n", [0.0] * 4)]), "size"),
    (_with([_double(f"direction.arm1_joint{i}", 1.0) for i in range(34)]), "size"),
    (_with([_double("gain.arm1_joint1", 1.0)]), "unknown parameter"),
    (_with([_integer("direction.arm1_joint1", -1)]), "type"),
    (_with([_integer("schedule.index", 0)]), "schedule fields"),
    (_with([_double("direction.arm1_joint1", math.nan)]), "value"),
    (_with([_double("direction.arm3_joint1", -1.0)]), "value"),
])
def test_each_refusal_says_which_of_a_fixed_set_of_kinds_it_is(msg, kind):
    """The simulator keys its throttled lines by kind: one shared key let one reason
    hide every other."""
    with pytest.raises(FaultMessageError) as caught:
        decode(msg, healthy_faults(6, 2), JOINTS, ARMS)
    assert caught.value.kind == kind and kind in REFUSAL_KINDS


@pytest.mark.parametrize("msg, field, why", [
    (_with([_array("wrench.arm1.force_n", [0.0] * 10**6)]), "wrench.arm1.force_n",
     "expected 3 numbers, got 1000000"),
    (_with([_double(f"direction.arm1_joint{i}", 1.0) for i in range(10**5)]),
     "changed_parameters", "100000 parameters; a fault message names at most 33"),
])
def test_a_huge_message_is_refused_before_it_is_read(msg, field, why):
    """Every element was read and checked before the length: a 1e6-element wrench took
    0.67 s, 1e5 parameters 0.37 s (of the simulator's loop); now tens of microseconds."""
    started = time.perf_counter()
    with pytest.raises(FaultMessageError, match=why) as caught:
        decode(msg, healthy_faults(6, 2), JOINTS, ARMS)
    elapsed_s = time.perf_counter() - started
    assert caught.value.field == field and caught.value.kind == "size"
    assert elapsed_s < 0.01, elapsed_s


def test_a_stamp_before_zero_is_refused():
    msg = encode(1.0, {"direction.arm1_joint1": -1.0}, complete=False, source="/t")
    msg.stamp.sec = -1
    with pytest.raises(ConfigError, match="stamp: expected a sim time >= 0"):
        decode(msg, healthy_faults(6, 2), JOINTS, ARMS)


@pytest.mark.parametrize("onset_s, stamp", [
    (0.0, 0), (1.5, 1_500_000_000),
    (2147483647.999999999, MAX_STAMP_NS),  # the latest stamp; as a double it is 2**31 s
    (float(2**31), MAX_STAMP_NS),
])
def test_every_time_a_stamp_holds_is_an_onset(onset_s, stamp):
    msg = encode(onset_s, {"direction.arm1_joint1": -1.0}, complete=False, source="/t")
    assert stamp_ns(msg.stamp) == stamp
    assert decode(msg, healthy_faults(6, 2), JOINTS, ARMS).onset_s == stamp / NS_PER_S


@pytest.mark.parametrize("onset_s", [-1e-9, float(2**31) + 1e-6, math.inf, math.nan])
def test_an_onset_no_stamp_holds_is_refused(onset_s):
    with pytest.raises(ValueError, match="the times a ROS stamp holds"):
        encode(onset_s, {"direction.arm1_joint1": -1.0}, complete=False, source="/t")


def test_the_analysis_reads_a_schedule_phase_from_a_bags_bytes():
    """rosbags' Jazzy typestore writes and reads the type; the analysis needs no model."""
    timeline = load_timeline(CONFIG / "study_paper.yaml", JOINTS, ARMS)
    msg = schedule_messages(timeline, JOINTS, ARMS)[2]
    data = bytes(typestore().serialize_cdr(rosbags_message(msg, FAULT_TYPE), FAULT_TYPE))
    phase = schedule_phase(decode_cdr(data, FAULT_TYPE))
    assert (phase.onset_s, phase.phase, phase.index, phase.count) == (
        20.0, "p3_arm1_joint1_reversed", 2, 4)
    assert phase.direction_gains["arm1_joint1"] == -1.0 and phase.arms == ("arm1", "arm2")
    manual = encode(3.0, {"direction.arm1_joint1": -1.0}, complete=False, source="/scenario")
    assert schedule_phase(manual) is None


def _schedule() -> tuple[list[ParameterEvent], ParameterEvent]:
    timeline = load_timeline(CONFIG / "study_paper.yaml", JOINTS, ARMS)
    messages = schedule_messages(timeline, JOINTS, ARMS)
    return messages, schedule_message(messages)


def test_the_one_message_schedule_decodes_to_the_messages_it_carries():
    messages, whole = _schedule()
    assert whole.node == "/scenario" and not whole.changed_parameters
    one_by_one = [decode(m, healthy_faults(6, 2), JOINTS, ARMS) for m in messages]
    together = decode_schedule(whole, JOINTS, ARMS)
    assert [(f.onset_s, f.phase, f.index, f.count) for f in together] == [
        (f.onset_s, f.phase, f.index, f.count) for f in one_by_one]
    assert all(_same(a.state, b.state) for a, b in zip(together, one_by_one, strict=True))
    timeline = load_timeline(CONFIG / "study_paper.yaml", JOINTS, ARMS)
    assert schedule_phases_of(whole) == schedule_phases(timeline, JOINTS, ARMS)


def test_the_analysis_reads_the_one_message_schedule_from_a_bags_bytes():
    _, whole = _schedule()
    data = bytes(typestore().serialize_cdr(rosbags_message(whole, FAULT_TYPE), FAULT_TYPE))
    phases = schedule_phases_of(decode_cdr(data, FAULT_TYPE))
    assert [p.phase for p in phases] == ["p1_nominal", "p2_external_force",
                                         "p3_arm1_joint1_reversed", "p4_arm2_joint1_reversed"]


def _renamed(whole: ParameterEvent, old: str, new: str | None) -> ParameterEvent:
    """`whole` with parameter `old` renamed `new` (None: left out)."""
    params = []
    for p in whole.new_parameters:
        if p.name != old:
            params.append(p)
        elif new is not None:
            params.append(Parameter(name=new, value=p.value))
    return ParameterEvent(node=whole.node, new_parameters=params)


@pytest.mark.parametrize("change, field, why", [
    (("0.direction.arm1_joint1", "x.direction.arm1_joint1"), "x.direction.arm1_joint1",
     "expected <index>.<fault parameter>"),
    (("0.direction.arm1_joint1", "00.direction.arm1_joint1"), "00.direction.arm1_joint1",
     "expected <index>.<fault parameter>"),
    ((f"1.{ONSET_NS}", None), f"1.{ONSET_NS}", "expected an integer onset"),
    (("2.schedule.index", None), "2.schedule.index", "go together"),
    (("3.direction.arm1_joint1", "3.direction.arm3_joint1"), "3.direction.arm3_joint1",
     "unknown joint"),
    (("3.schedule.index", f"{MAX_SCHEDULE_MESSAGES}.schedule.index"),
     f"{MAX_SCHEDULE_MESSAGES}.schedule.index", f"at most {MAX_SCHEDULE_MESSAGES} messages"),
])
def test_a_bad_schedule_message_is_refused_whole_naming_the_field(change, field, why):
    _, whole = _schedule()
    with pytest.raises(FaultMessageError) as caught:
        decode_schedule(_renamed(whole, *change), JOINTS, ARMS)
    text = str(caught.value)
    assert text.startswith(f"/scenario/schedule: {field}: ") and why in text, text


def test_a_schedule_message_holds_the_whole_schedule():
    messages, _ = _schedule()
    part = schedule_message(messages[:3])  # count says 4
    with pytest.raises(FaultMessageError, match="a whole schedule: messages 0 .. "
                                                 "schedule.count - 1 each at its own index"):
        decode_schedule(part, JOINTS, ARMS)
    swapped = schedule_message([messages[1], messages[0], *messages[2:]])
    with pytest.raises(FaultMessageError, match="0.schedule.index: a whole schedule"):
        decode_schedule(swapped, JOINTS, ARMS)
    with pytest.raises(FaultMessageError, match="a schedule is whole"):
        decode_schedule(ParameterEvent(changed_parameters=list(part.new_parameters)),
                        JOINTS, ARMS)


def test_a_huge_schedule_message_is_refused_before_it_is_read():
    params = [_double(f"{i % 7}.direction.arm1_joint1", 1.0) for i in range(10**5)]
    started = time.perf_counter()
    with pytest.raises(FaultMessageError, match="100000 parameters; a schedule names at most"):
        decode_schedule(ParameterEvent(new_parameters=params), JOINTS, ARMS)
    assert time.perf_counter() - started < 0.01


def test_the_pure_codec_knows_rcl_interfaces_parameter_types():
    """faults.py decodes without ROS, so it writes ParameterType's values out: they must be
    rcl_interfaces' own."""
    names = [n for n in dir(ParameterType) if n.startswith("PARAMETER_")]
    assert names and all(getattr(faults.ParameterType, n) == getattr(ParameterType, n)
                         for n in names)
