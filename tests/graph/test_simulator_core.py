"""The simulator's command gate and fault schedule, without middleware."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dualarm_msgs_util.config import ConfigError
from dualarm_sim.fault_messages import encode, schedule_messages
from dualarm_sim.faults import MAX_SCHEDULE_MESSAGES, FaultMessage, decode
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.safe_action import SafeSettings
from dualarm_sim.scenario import healthy_faults, load_timeline
from dualarm_sim.simulator import MAX_PENDING_FAULTS, CommandRejected, FaultRejected, SimulatorCore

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
    core.safe.settings = dataclasses.replace(core.safe.settings, safe_action="brake")
    core.plant.reset(core.plant.q_rad, np.full(6, 0.5))
    result = core.step()
    assert result.safe
    np.testing.assert_allclose(result.torque_nm, -5.0 * 0.5)


def test_fault_schedule_applies_at_the_onset_step(core):
    joints, arms = core.joint_names, core.arm_names
    timeline = load_timeline(CONFIG / "study_paper.yaml", joints, arms)
    for msg in schedule_messages(timeline, joints, arms):
        core.add_fault(decode(msg, core.faults, joints, arms))
    assert core.schedule_complete
    core.offer_command(joints, np.zeros(6), 0)
    while core.t_s < 20.0 - 1e-9:
        result = core.step()
        assert result.direction_gain[0] == 1.0
    assert core.step().direction_gain[0] == -1.0  # the step starting at t = 20 s


def test_a_partial_fault_message_changes_only_what_it_names(core):
    joints, arms = core.joint_names, core.arm_names
    first = decode(encode(0.0, {"direction.arm2_joint2": -0.3}, complete=False, source="/t"),
                   core.faults, joints, arms)
    second = decode(encode(0.0, {"wrench.arm1.force_n": [1.0, 0.0, 0.0]}, complete=False,
                           source="/t"), first.state, joints, arms)
    assert second.state.direction_gain[4] == -0.3
    assert second.state.wrench_world[0, 0] == 1.0
    assert np.all(healthy_faults(6, 2).direction_gain == 1.0)


# -- the safe action (#11 item 8) -------------------------------------------------------------
HOLD_TOLERANCE_RAD = np.deg2rad(2.0)
FIVE_S = 500  # periods of 10 ms


def _q0_deg(*arm: float) -> np.ndarray:
    return np.deg2rad(list(arm) * 2)


@pytest.mark.parametrize("q0_rad, fault", [
    (_q0_deg(90.0, 10.0, -20.0), None),
    (_q0_deg(90.0, 0.0, 0.0), None),            # the study's start pose
    (_q0_deg(0.0, 0.0, 0.0), None),             # links horizontal: the most gravity
    (_q0_deg(0.0, 0.0, 0.0), "mass"),           # arm1 x1.5, arm2 x0.5: the nominal G is off
    (_q0_deg(90.0, 30.0, -60.0), "force"),      # 10 N down on each tool
], ids=["fixture", "study", "horizontal", "mass-fault", "tool-force"])
def test_without_commands_the_arm_is_held_within_2_deg_for_5_s(plant_arms, q0_rad, fault):
    core = SimulatorCore(MultiArmPlant(plant_arms), 10_000_000, 5.0, q0_rad)
    faults = healthy_faults(6, 2)
    if fault == "mass":
        faults.mass_scale[:] = [1.5, 0.5]
    if fault == "force":
        faults.wrench_world[:, 2] = -10.0
    core.plant.apply_faults(faults)
    for _ in range(FIVE_S):
        assert core.step(use_command=False).safe
        drift = np.abs(core.plant.q_rad - q0_rad)
        assert np.all(drift < HOLD_TOLERANCE_RAD), (core.t_s, np.rad2deg(drift))


@pytest.mark.parametrize("command_nm", [[0.0] * 6, [5.0, 20.0, 5.0, -5.0, -20.0, -5.0]],
                         ids=["falling", "driven"])
def test_commands_stopping_while_the_arm_moves_stop_it_and_hold_where_it_stops(core,
                                                                               command_nm):
    """The hold set-point ramps each joint from its velocity at the moment the safe
    action engages down to rest at decel_rad_s2; the arm is held where the ramp ends."""
    core.offer_command(core.joint_names, command_nm, 0)
    for _ in range(30):
        core.step()
    q_engage, dq_engage = core.plant.q_rad.copy(), core.plant.dq_rad_s.copy()
    assert np.max(np.abs(dq_engage)) > 2.0  # really moving
    core.step(use_command=False)
    decel = core.safe.settings.hold_decel_rad_s2
    stop = core.safe.stop_position_rad
    np.testing.assert_allclose(stop, q_engage + dq_engage * np.abs(dq_engage) / (2 * decel))
    stopped_at_s = core.safe.stop_time_s()
    assert stopped_at_s < 1.0
    for _ in range(FIVE_S):
        core.step(use_command=False)
        if core.t_s >= stopped_at_s:
            drift = np.abs(core.plant.q_rad - stop)
            assert np.all(drift < HOLD_TOLERANCE_RAD), (core.t_s, np.rad2deg(drift))
    assert np.max(np.abs(core.plant.dq_rad_s)) < 1e-6


def test_a_command_releases_the_hold_and_the_next_silence_holds_anew(core):
    core.step(use_command=False)
    first = core.safe.stop_position_rad.copy()
    core.offer_command(core.joint_names, [0.0] * 6, 0)
    for _ in range(20):
        core.step()
    assert not core.safe.engaged
    core.step(use_command=False)
    assert np.max(np.abs(core.safe.stop_position_rad - first)) > HOLD_TOLERANCE_RAD


def test_effort_reports_the_torque_really_applied_after_saturation(core):
    joints = core.joint_names
    core.offer_command(joints, [1e6, -1e6, 3.0, 0.0, 0.0, 0.0], 0)
    np.testing.assert_array_equal(core.reported_effort_nm(), np.zeros(6))  # nothing yet
    core.step()
    np.testing.assert_array_equal(core.reported_effort_nm(), [100.0, -100.0, 3.0, 0, 0, 0])
    held = core.step(use_command=False)  # the controller went silent: the safe torque
    assert held.safe
    np.testing.assert_array_equal(core.reported_effort_nm(), held.torque_nm)
    assert abs(held.torque_nm[2] - 3.0) > 1.0
    core.plant.reset(core.plant.q_rad + 1.0)  # pushed 1 rad away: Kp * 1 rad > the limit
    pushed = core.step(use_command=False)
    np.testing.assert_array_equal(np.abs(pushed.torque_nm[[0, 3]]), [100.0, 100.0])
    np.testing.assert_array_equal(core.reported_effort_nm(), pushed.torque_nm)


def test_the_zero_policy_applies_no_torque(core):
    core.safe.settings = dataclasses.replace(core.safe.settings, safe_action="zero")
    core.plant.reset(core.plant.q_rad, np.full(6, 0.5))
    np.testing.assert_array_equal(core.step().torque_nm, np.zeros(6))


@pytest.mark.parametrize("change, field", [
    ({"safe_action": "float"}, "safe_action"), ({"hold_kp_nm_rad": -1.0}, "hold_kp_nm_rad"),
    ({"hold_kd_nm_s_rad": np.nan}, "hold_kd_nm_s_rad"),
    ({"hold_decel_rad_s2": 0.0}, "hold_decel_rad_s2"),
    ({"safe_damping_nm_s_rad": np.inf}, "safe_damping_nm_s_rad")])
def test_bad_safe_settings_are_refused_by_name(change, field):
    """They come from the simulator's parameters: bad input, a ConfigError naming it."""
    with pytest.raises(ConfigError, match=f"^{field}: "):
        SafeSettings(**change)


# -- stamps (#11 item 7) ----------------------------------------------------------------------
PERIOD_NS = 10_000_000


@pytest.fixture()
def realtime_core(plant_arms):
    """A core that checks stamps (the node's realtime mode), 0.2 s into a run."""
    core = SimulatorCore(MultiArmPlant(plant_arms), PERIOD_NS, 5.0, np.zeros(6),
                         max_command_age_ns=50_000_000)
    for _ in range(20):
        core.step(use_command=False)
    return core


@pytest.mark.parametrize("age_ns, kind", [
    (14 * 10**9, "stale stamp"),             # what the issue saw: 14 s in the past
    (50_000_000 + 1, "stale stamp"),         # just past max_command_age_s
    (-1, "future stamp"),                    # a state not yet published
    (-2 * 10**18, "future stamp"),           # 2e9 s in the future (another clock)
])
def test_stale_and_future_stamps_are_refused_and_counted(realtime_core, age_ns, kind):
    core = realtime_core
    with pytest.raises(CommandRejected, match=kind) as refused:
        core.offer_command(core.joint_names, [1.0] * 6, core.t_ns - age_ns)
    assert refused.value.kind == kind
    assert core.rejected == {kind: 1}
    assert core.command_nm is None


@pytest.mark.parametrize("age_ns", [0, PERIOD_NS, 50_000_000], ids=["now", "1 period",
                                                                    "at the limit"])
def test_fresh_stamps_are_applied(realtime_core, age_ns):
    core = realtime_core
    core.offer_command(core.joint_names, [1.0] * 6, core.t_ns - age_ns)
    assert not core.rejected
    np.testing.assert_array_equal(core.step().torque_nm, np.ones(6))


def test_a_zero_stamp_is_the_state_at_t0_and_goes_stale(realtime_core):
    """Stamp 0 once meant "unstamped" and was never checked: the soak's hostile publisher
    drove the arms with 1e12 N*m commands stamped 0 for as long as it liked."""
    core = realtime_core
    assert core.t_ns > 50_000_000
    with pytest.raises(CommandRejected, match="stale stamp"):
        core.offer_command(core.joint_names, [1e12] * 6, 0)
    assert core.command_nm is None


def test_the_age_limit_is_never_shorter_than_one_period(realtime_core):
    """An answer to the previous state is fresh whatever max_command_age_s says."""
    core = realtime_core
    core.max_command_age_ns = 1
    core.offer_command(core.joint_names, [1.0] * 6, core.t_ns - PERIOD_NS)
    with pytest.raises(CommandRejected, match="stale stamp"):
        core.offer_command(core.joint_names, [1.0] * 6, core.t_ns - PERIOD_NS - 1)


def test_without_an_age_limit_lockstep_stamps_are_not_checked(core):
    for _ in range(3):
        core.step(use_command=False)
    core.offer_command(core.joint_names, [1.0] * 6, 5)
    core.offer_command(core.joint_names, [1.0] * 6, core.t_ns + 10**15)
    assert not core.rejected


def test_rejections_are_counted_by_kind_whatever_the_input(core):
    for i in range(100):
        with pytest.raises(CommandRejected):
            core.offer_command([f"ghost{i}_{j}" for j in range(6)], [0.0] * 6, 0)
    with pytest.raises(CommandRejected, match=r"\(\+94 more\)"):
        core.offer_command([f"ghost{j}" for j in range(100)], [0.0] * 100, 0)
    assert core.rejected == {"unknown joint": 101}



def test_the_fault_schedule_is_bounded(core):
    """A flood of valid fault messages with future onsets grew the schedule, and the cost
    of every later message, without bound."""
    for i in range(MAX_PENDING_FAULTS):
        assert core.add_fault(FaultMessage(100.0 + i, core.faults, False, "manual")) is None
    with pytest.raises(FaultRejected, match="already wait"):
        core.add_fault(FaultMessage(100.0 + MAX_PENDING_FAULTS, core.faults, False, "late"))
    assert core.pending_faults == MAX_PENDING_FAULTS


def test_a_flood_due_far_ahead_cannot_block_a_fault_due_now(core):
    """1000 faults due at 2.1e9 s filled the schedule: a fault set by hand for now was
    refused ("1000 fault messages already wait") and never acted."""
    far = healthy_faults(6, 2)
    for i in range(MAX_PENDING_FAULTS):
        core.add_fault(FaultMessage(2.1e9 + i, far, False, "flood"))
    now = healthy_faults(6, 2)
    now.direction_gain[2] = -1.0
    evicted = core.add_fault(FaultMessage(0.0, now, False, "dualarm fault"))
    assert evicted is not None and evicted.onset_s == 2.1e9 + MAX_PENDING_FAULTS - 1
    assert core.pending_faults == MAX_PENDING_FAULTS
    core.step()
    assert core.faults.direction_gain[2] == -1.0


def test_schedule_messages_are_kept_apart_from_the_bounded_others(core):
    joints, arms = core.joint_names, core.arm_names
    for i in range(MAX_PENDING_FAULTS):
        core.add_fault(FaultMessage(100.0 + i, core.faults, False, "flood"))
    timeline = load_timeline(CONFIG / "study_paper.yaml", joints, arms)
    messages = schedule_messages(timeline, joints, arms)
    for msg in messages:
        assert core.add_fault(decode(msg, core.faults, joints, arms)) is None
    assert core.schedule_complete
    assert core.pending_faults == MAX_PENDING_FAULTS + len(messages)
    again = decode(messages[0], core.faults, joints, arms)
    assert core.knows(again) and core.add_fault(again) is None  # once per index
    assert core.pending_faults == MAX_PENDING_FAULTS + len(messages)


def test_a_schedule_longer_than_the_limit_is_refused(core):
    msg = encode(1.0, {}, complete=True, source="/t", index=0, count=MAX_SCHEDULE_MESSAGES + 1)
    with pytest.raises(ConfigError, match="schedule.count: a schedule of at most"):
        decode(msg, core.faults, core.joint_names, core.arm_names)
