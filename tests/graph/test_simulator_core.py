"""The simulator's command gate and fault schedule, without middleware."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_sim.faults import decode, encode, schedule_messages
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.scenario import healthy_faults, load_timeline
from dualarm_sim.simulator import CommandRejected, SimulatorCore

from ..conftest import CONFIG


@pytest.fixture()
def core(plant_arms):
    q0 = np.deg2rad([90.0, 10.0, -20.0, 90.0, 10.0, -20.0])
    return SimulatorCore(MultiArmPlant(plant_arms), 10_000_000, 5.0, q0)


def test_command_by_name_in_any_order(core):
    names = list(reversed(core.joint_names))
    core.offer_command(names, [6.0, 5.0, 4.0, 3.0, 2.0, 1.0], 0)
    np.testing.assert_array_equal(core.command_nm, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])


@pytest.mark.parametrize("names, efforts, reason", [
    (["arm1_joint1"] * 6, [0.0] * 6, "twice"),
    (["arm1_joint1", "arm1_joint2", "arm1_joint3", "arm2_joint1", "arm2_joint2", "arm3_joint3"],
     [0.0] * 6, "unknown joints ['arm3_joint3']"),
    (["arm1_joint1", "arm1_joint2"], [0.0, 0.0], "missing joints"),
    (["arm1_joint1", "arm1_joint2", "arm1_joint3", "arm2_joint1", "arm2_joint2", "arm2_joint3"],
     [0.0] * 5, "6 joint names but 5 efforts"),
    (["arm1_joint1", "arm1_joint2", "arm1_joint3", "arm2_joint1", "arm2_joint2", "arm2_joint3"],
     [0.0, np.nan, 0.0, np.inf, 0.0, 0.0], "non-finite effort for joints ['arm1_joint2', "
                                            "'arm2_joint1']"),
])
def test_bad_commands_are_rejected_named_and_counted(core, names, efforts, reason):
    with pytest.raises(CommandRejected, match=reason.replace("[", r"\[").replace("]", r"\]")):
        core.offer_command(names, efforts, 0)
    assert sum(core.rejected.values()) == 1
    assert core.command_nm is None


def test_without_a_command_the_safe_torque_brakes(core):
    core.plant.reset(core.plant.q_rad, np.full(6, 0.5))
    result = core.step()
    assert result.safe
    np.testing.assert_allclose(result.torque_nm, -5.0 * 0.5)


def test_fault_schedule_applies_at_the_onset_step(core):
    joints, arms = core.joint_names, core.arm_names
    timeline = load_timeline(CONFIG / "study_paper.yaml", joints, arms)
    for text in schedule_messages(timeline, joints, arms):
        core.add_fault(decode(text, core.faults, joints, arms))
    assert core.schedule_complete
    core.offer_command(joints, np.zeros(6), 0)
    while core.t_s < 20.0 - 1e-9:
        result = core.step()
        assert result.direction_gain[0] == 1.0
    assert core.step().direction_gain[0] == -1.0  # the step starting at t = 20 s


def test_a_partial_fault_message_changes_only_what_it_names(core):
    joints, arms = core.joint_names, core.arm_names
    first = decode(encode(0.0, {"direction": {"arm2_joint2": -0.3}}, complete=False),
                   core.faults, joints, arms)
    second = decode(encode(0.0, {"wrench": {"arm1": {"force_n": [1.0, 0.0, 0.0]}}},
                           complete=False), first.state, joints, arms)
    assert second.state.direction_gain[4] == -0.3
    assert second.state.wrench_world[0, 0] == 1.0
    assert np.all(healthy_faults(6, 2).direction_gain == 1.0)
