"""Phase spans come from one function of the fault schedule, for the headless study (from
the timeline) and for graph runs and bags (from the messages the scenario node sends)."""

from __future__ import annotations

from dualarm_sim.fault_messages import schedule_messages
from dualarm_sim.faults import schedule_phases
from dualarm_sim.scenario import load_timeline
from dualarm_study.analysis.assemble import RunAssembler
from dualarm_study.analysis.metrics import PhaseSpan, phase_spans

JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
ARMS = ["arm1", "arm2"]

#: Gaps (the defaults) before the first phase and between phases; phase names that look
#: like the schedule's own labels for the gaps are still phases.
SCENARIO = """
scenario:
  ros__parameters:
    duration_s: 4.0
    reference: {offset_deg: [90.0, 0.0, 0.0], amplitude_deg: [30.0], frequency_hz: [0.1]}
    phases:
      after_lunch: {t_start_s: 0.5, t_end_s: 1.0}
      defaults:
        t_start_s: 1.0
        t_end_s: 2.0
        direction: {arm1_joint1: -1.0}
      reversed_again:
        t_start_s: 2.5
        t_end_s: 3.5
        direction: {arm1_joint1: -1.0}
"""
EXPECTED = [PhaseSpan("after_lunch", 0.5, 1.0, False),
            PhaseSpan("defaults", 1.0, 2.0, True),
            PhaseSpan("reversed_again", 2.5, 3.5, True)]  # after healthy defaults again


def test_the_timeline_and_the_messages_give_the_same_phases(tmp_path):
    path = tmp_path / "gaps.yaml"
    path.write_text(SCENARIO)
    timeline = load_timeline(path, JOINTS, ARMS)
    assert phase_spans(schedule_phases(timeline, JOINTS, ARMS), JOINTS, 4.0) == EXPECTED
    assembler = RunAssembler(JOINTS, len(ARMS))
    for msg in schedule_messages(timeline, JOINTS, ARMS):
        assembler.add_fault(msg)
        assembler.add_fault(msg)  # a message read twice counts once
    assert assembler.phases(4.0) == EXPECTED
