"""Re-entry after a pause, without middleware (#22 item 3): the simulator's and the
controller's cores in a realtime schedule, where the controller misses states (a
paused process) or its commands do not act (lost), and the drives apply their safe
action meanwhile. The graph test with a real SIGSTOP is tests/graph/test_controller_stall.py.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from dualarm_controller.controller import ControllerCore
from dualarm_controller.laws import make_law
from dualarm_controller.reentry import ReentryBlend, ReentryConfig
from dualarm_description.model import build_model
from dualarm_msgs_util.errors import RefusedInput
from dualarm_msgs_util.stamps import period_ns_of
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.simulator import DEFAULT_MAX_COMMAND_AGE_S, CommandRejected, SimulatorCore
from dualarm_study.spec import load_spec

from ..graph.scenarios import paper_first_phase

#: The simulator's default command timeout (simulator node): it then applies its safe
#: action (hold), as it does over the graph.
COMMAND_TIMEOUT_PERIODS = 10
#: The goal of #22: the error back under 1 deg within 1 s of the controller's return.
GOAL_ERROR_DEG = 1.0
GOAL_WITHIN_S = 1.0
PAUSE_AT_S = 2.0
AFTER_S = 2.0


@dataclass
class PauseRun:
    worst_error_after_deg: np.ndarray  # per period after the pause
    sign_changes: int                  # of the direction estimate, over the whole run
    limit_hits: int
    resyncs: dict[str, int]


def run_with_pause(pause_s: float, *, backlog: bool, lose_commands: bool = False,
                   law_name: str = "proposed") -> PauseRun:
    """The fault-free paper scenario in realtime with the controller away for `pause_s`
    from PAUSE_AT_S: paused (it sees no state; on return it gets the whole backlog in
    order if `backlog`, as a node that takes every queued message did, else the newest
    only), or, with `lose_commands`, seeing every state while none of its commands
    reaches the drives."""
    spec = load_spec(paper_first_phase(Path(_tmp()), duration_s=40.0))
    config = spec.law_config(law_name)
    period = period_ns_of(spec.rate_hz)
    timeline = spec.timeline
    sim = SimulatorCore(MultiArmPlant(spec.plant_model()), period, 5.0,
                        timeline.reference.evaluate(0.0)[0], nominal=build_model(spec.description),
                        max_command_age_ns=int(DEFAULT_MAX_COMMAND_AGE_S * 1e9))
    sim.plant.apply_faults(timeline.faults_at(0.0))
    law = make_law(law_name, spec.model, config.gains, config.dt_s)
    core = ControllerCore(law, timeline.reference, period, config.reentry)
    rate = spec.rate_hz
    away = range(int(PAUSE_AT_S * rate), int((PAUSE_AT_S + pause_s) * rate))
    steps = int((PAUSE_AT_S + pause_s + AFTER_S) * rate)
    last_command, queued, errors, gains = None, [], [], []
    for k in range(steps):
        state = (sim.measured_q_rad.copy(), sim.measured_dq_rad_s.copy(), sim.t_ns,
                 sim.reported_effort_nm())
        if k in away and not lose_commands:
            queued.append(state)
        else:
            batch = (queued if backlog else []) + [state]
            queued = []
            for q, dq, stamp, effort in batch:
                out = core.on_state(q, dq, stamp, effort)
                if out is None or (lose_commands and k in away):
                    continue
                try:
                    sim.offer_command(sim.joint_names, out.torque_nm, stamp)
                    last_command = k
                except CommandRejected:  # stale: answers a state of the past
                    pass
        fresh = last_command is not None and k - last_command <= COMMAND_TIMEOUT_PERIODS
        result = sim.step(use_command=fresh)
        error = result.q_rad - timeline.reference.evaluate(result.t_ns * 1e-9)[0]
        errors.append(np.rad2deg(np.max(np.abs(error))))
        gains.append(np.sign(law.direction.drive_gain))
    hits = sim.plant.limit_hit_counts()
    return PauseRun(np.array(errors[int((PAUSE_AT_S + pause_s) * rate):]),
                    int(np.count_nonzero(np.diff(np.array(gains), axis=0))),
                    sum(sum(kind.values()) for kind in hits.values()), dict(core.resyncs))


def _tmp() -> str:
    import tempfile

    return tempfile.mkdtemp(prefix="dualarm_reentry_")


def _settled_after_s(errors_deg: np.ndarray, rate_hz: float = 100.0) -> float:
    """Time after the return from which the error stays under the goal."""
    above = np.flatnonzero(errors_deg >= GOAL_ERROR_DEG)
    return 0.0 if above.size == 0 else (above[-1] + 1) / rate_hz


@pytest.mark.parametrize("pause_s", [0.3, 3.0])
@pytest.mark.parametrize("backlog", [True, False], ids=["whole-backlog", "newest-only"])
def test_a_paused_controller_takes_the_arms_up_again_without_a_false_switch(pause_s, backlog):
    """Before the fix the backlog drove the estimate of arm2_joint1 negative (a false
    reversal), the arms to their stops and the error to 469 deg."""
    run = run_with_pause(pause_s, backlog=backlog)
    assert run.sign_changes == 0
    assert run.limit_hits == 0
    assert _settled_after_s(run.worst_error_after_deg) <= GOAL_WITHIN_S, run
    assert sum(run.resyncs.values()) >= 1


def test_lost_commands_are_seen_in_the_reported_effort_and_resynchronise_the_law():
    run = run_with_pause(0.3, backlog=False, lose_commands=True)
    assert run.resyncs.get("commands not applied", 0) >= 1
    assert run.sign_changes == 0 and run.limit_hits == 0
    assert _settled_after_s(run.worst_error_after_deg) <= GOAL_WITHIN_S


def _core(nominal_arms, law="ssmc") -> ControllerCore:
    spec = load_spec(paper_first_phase(Path(_tmp()), duration_s=2.0))
    config = spec.law_config(law)
    return ControllerCore(make_law(law, nominal_arms, config.gains, config.dt_s),
                          spec.timeline.reference, period_ns_of(spec.rate_hz), config.reentry)


def test_one_stray_stamp_does_not_move_the_controllers_time(nominal_arms):
    core = _core(nominal_arms)
    q, dq, p = np.array([np.pi / 2, 0.0, 0.0] * 2), np.zeros(6), core.period_ns
    core.on_state(q, dq, 0)
    core.on_state(q, dq, p)
    assert core.on_state(q, dq, 10**18) is None       # far ahead: waits for confirmation
    assert core.on_state(q, dq, 2 * p).resynced is None  # the real stream goes on
    assert core.on_state(q, dq, 0) is None            # one step back: also unconfirmed
    out = core.on_state(q, dq, 3 * p)
    assert out.stamp_ns == 3 * p and out.resynced is None


def test_a_confirmed_jump_back_is_a_new_run_and_a_long_gap_a_resync(nominal_arms):
    core = _core(nominal_arms)
    q, dq, p = np.array([np.pi / 2, 0.0, 0.0] * 2), np.zeros(6), core.period_ns
    for k in range(5):
        core.on_state(q, dq, k * p)
    assert core.on_state(q, dq, 0) is None
    assert core.on_state(q, dq, p).resynced == "new run"
    assert core.on_state(q, dq, 50 * p).resynced == "gap"
    assert core.on_state(q, dq, 51 * p).resynced is None


def test_states_the_core_cannot_answer_are_refused_with_a_reason(nominal_arms):
    core = _core(nominal_arms)
    q, dq = np.array([np.pi / 2, 0.0, 0.0] * 2), np.zeros(6)
    with pytest.raises(RefusedInput, match="before t = 0") as refused:
        core.on_state(q, dq, -1)
    assert refused.value.kind == "negative stamp"
    with pytest.raises(RefusedInput, match="sensor fault"):
        core.on_state(np.full(6, 1e308), dq, 0)
    with pytest.raises(RefusedInput, match="sensor fault"):
        core.on_state(q, np.full(6, -1e308), 0)
    assert core.on_state(q, dq, 0).torque_nm.shape == (6,)


def test_the_blend_starts_at_the_measured_state_and_merges_into_the_reference():
    config = ReentryConfig()
    blend = ReentryBlend(config)
    t0 = 3.0

    def reference(t):
        return np.sin([t, 2 * t]), np.cos([t, 2 * t]) * [1, 2], -np.sin([t, 2 * t]) * [1, 4]

    q0, dq0 = np.array([0.5, -0.3]), np.array([0.0, 0.1])
    blend.start(t0, q0, dq0, reference(t0))
    q, dq, ddq = blend.apply(t0, reference(t0))
    np.testing.assert_allclose(q, q0, atol=1e-12)
    np.testing.assert_allclose(dq, dq0, atol=1e-12)
    np.testing.assert_allclose(ddq, 0.0, atol=1e-9)  # the held arm does not accelerate
    times = t0 + np.linspace(0.0, blend.duration_s, 400)
    offsets = np.array([blend.apply(t, reference(t))[2] - reference(t)[2] for t in times])
    # The blend's own acceleration keeps to its bound (or to the reference's at t0, which
    # it must cancel there to start from an arm at rest).
    bound = max(config.blend_accel_rad_s2, np.max(np.abs(reference(t0)[2])))
    assert np.max(np.abs(offsets)) <= 1.05 * bound
    end = t0 + blend.duration_s
    for got, want in zip(blend.apply(end, reference(end)), reference(end), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-9)
    blend.apply(end + 0.01, reference(end + 0.01))
    assert not blend.active
