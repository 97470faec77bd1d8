"""Direction faults at 100 Hz: the robust estimator (default) and the literal `paper` law."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dualarm_controller.direction.config import DirectionConfig
from dualarm_controller.direction.estimator import DirectionEstimator
from dualarm_controller.direction.evidence import fit_event
from dualarm_controller.direction.records import Reading, SentCommand, applied_gain
from dualarm_controller.gains import load_controller_config
from dualarm_controller.laws import make_law
from dualarm_controller.nussbaum import NussbaumGain
from dualarm_study.analysis.metrics import direction_switches
from dualarm_study.sweep.cases import SweepCase, ToolForce, draw_cases
from dualarm_study.sweep.config import SweepConfig, load_sweep_config
from dualarm_study.sweep.engines import run_sweep
from dualarm_study.sweep.scoring import evaluate, passes, summary


@pytest.fixture(scope="module")
def sweep_config() -> SweepConfig:
    return load_sweep_config()


def test_estimator_finds_a_reversed_toy_joint_and_stays_bounded():
    """One joint m q'' = b u + w, b: +1 -> -1 at 1 s, a force step at 0.5 s; u = -k(q, dq)/b_hat."""
    dt, m, sub = 0.01, 0.5, 10
    est = DirectionEstimator(1, 1, DirectionConfig(mode="robust"), dt)
    q, dq, b, w = 0.1, 0.0, 1.0, 0.0
    gains, dithers, sent = [], 0.5, None
    for k in range(300):
        t = k * dt
        b = -1.0 if t >= 1.0 else 1.0
        w = 2.0 if t >= 0.5 else 0.0
        estimate = est.update(Reading(np.array([dq]), np.array([[m]]), np.zeros(1)), sent)
        tau0 = -m * (40.0 * q + 12.0 * dq) - dithers * np.sign(dq + 5.0 * q)
        tau = float(np.clip(estimate.applied_gain[0] * tau0, -100.0, 100.0))
        sent = SentCommand(np.array([tau]))
        for _ in range(sub):
            ddq = (b * tau + w) / m
            q, dq = q + dt / sub * dq, dq + dt / sub * ddq
        gains.append(estimate.applied_gain[0])
    gains = np.array(gains)
    assert np.all(gains[:100] > 0), "no switch before the reversal (the force step is no flip)"
    first_negative = int(np.argmax(gains < 0))
    assert 100 <= first_negative <= 103, "reversal found within 3 samples"
    assert np.all(gains[first_negative:] < 0)
    assert np.all(np.abs(gains) <= 1.0 / DirectionConfig(mode="robust").min_gain + 1e-12)
    assert abs(q) < 0.15, "settles at the PD's offset under the force (0.1 rad), no runaway"


def test_probe_only_while_s_keeps_its_sign():
    """The excitation probe is off while s chatters and alternates +-probe_nm once s
    has kept its sign for `probe_after` samples. Asking for the probe twice gives the
    same torque: s joins the probe's memory in the next update."""
    cfg = DirectionConfig(mode="robust")
    est = DirectionEstimator(1, 2, cfg, 0.01)
    still = Reading(np.zeros(2), np.eye(2), np.zeros(2))
    out, sent = [], None
    for k in range(8):
        est.update(still, sent)
        s = np.array([(-1.0) ** k, 1.0])
        out.append(est.probe_nm(s))
        np.testing.assert_array_equal(est.probe_nm(s), out[-1])
        sent = SentCommand(np.zeros(2), s)
    out = np.array(out)
    assert np.all(out[:, 0] == 0.0), "chattering joint: no probe"
    assert np.all(out[: int(cfg.probe_after), 1] == 0.0)
    on = out[int(cfg.probe_after):, 1]
    assert np.all(np.abs(on) == cfg.probe_nm) and np.all(on[1:] == -on[:-1])


def test_weak_toy_actuator_found_without_a_sign_change():
    """b: +1 -> +0.3 at 0.5 s on a joint whose command only ramps (s keeps its sign):
    the probe excites the slow tracking, |b| is found within 0.3 s, the sign never flips."""
    dt, m, sub = 0.01, 0.5, 10
    est = DirectionEstimator(1, 1, DirectionConfig(mode="robust"), dt)
    q, dq = 0.0, 0.0
    gains, sent = [], None
    for k in range(150):
        t = k * dt
        b = 0.3 if t >= 0.5 else 1.0
        qd, dqd, ddqd = 0.5 * t, 0.5, 0.0
        estimate = est.update(Reading(np.array([dq]), np.array([[m]]), np.zeros(1)), sent)
        s = np.array([(dq - dqd) + 8.0 * (q - qd)])
        tau0 = m * ddqd - 20.0 * m * s[0] + 2.0 + est.probe_nm(s)[0]
        tau = float(np.clip(estimate.applied_gain[0] * tau0, -100.0, 100.0))
        sent = SentCommand(np.array([tau]), s)
        for _ in range(sub):
            ddq = (b * tau - 2.0) / m
            q, dq = q + dt / sub * dq, dq + dt / sub * ddq
        gains.append(estimate.applied_gain[0])
    gains = np.array(gains)
    assert np.all(gains > 0), "a weaker actuator is no reversal"
    assert np.all(np.abs(gains[:50] - 1.0) < 0.25)
    assert np.all(gains[80:] > 2.0), "1/b near 1/0.3 within 0.3 s"


def test_paper_mode_is_the_literal_nussbaum_law(description):
    """`paper` uses exactly NussbaumGain: on the toy where it works, zeta moves and N < 0."""
    from dualarm_description.model import build_model

    arms = build_model(description)
    cfg = load_controller_config(None, arms.n_arms, arms.n_joints)
    gains = dataclasses.replace(cfg.gains, direction=DirectionConfig(mode="paper"))
    law = make_law("proposed", arms, gains, cfg.dt_s)
    assert law.direction is None and isinstance(law.nussbaum, NussbaumGain)
    tau = np.linspace(-1.0, 1.0, law.nv)
    np.testing.assert_array_equal(law.modelled_drive(tau), tau)
    np.testing.assert_array_equal(law.reaching_gain(np.eye(law.nv)), gains.k)
    # The toy of test_observer_and_nussbaum, driven through the law's own hooks.
    toy = NussbaumGain(1, sigma=1.0, dt_s=1e-3)
    law.nussbaum = toy
    x = np.array([0.5])
    for _ in range(20000):
        u0 = -2.0 * x
        u = law.direction_gain()[:1] * u0
        law.adapt(x, u0)
        x = x + 1e-3 * -1.0 * u
    assert np.ptp(toy.zeta) >= 0 and abs(toy.zeta[0]) > 0.5
    assert toy.gain[0] < 0.0 and abs(x[0]) < 1e-2


def test_robust_mode_is_the_default():
    cfg = load_controller_config(None, 2, 3)
    assert cfg.gains.direction.mode == "robust"


def test_seeded_sweep_of_reversals_recovers_within_goals(sweep_config):
    """Reversals (gain -1) of 1-3 joints, either arm, random times, restored, swapped or
    cumulative, half with 5-30 N tool forces and half with +-50 % mass errors."""
    config = dataclasses.replace(sweep_config, fault_gain_choices=(-1.0,))
    goals = config.goals
    for case in draw_cases(12, 11, config):
        r = evaluate(case, config=config)
        assert r["diverged_at_s"] is None, case
        assert r["saturation_max_s"] <= goals.saturation_s, case
        for ev in r["events"]:
            assert ev["recovery_s"] is not None and ev["recovery_s"] <= goals.recovery_s, \
                (case, ev)
            assert ev["peak_deg"] < goals.peak_deg, (case, ev)


# Former misses of the sweeps (seed 7 unless noted) and the change that fixed each
# (docs/direction-faults.md).
WEAK_CASES = [
    # elbow weakened to +0.3, no force, no mass error: its command only ramps
    SweepCase(index=22, kind="swap", mass_scales=None, tool_force=None,
              first_fault_s=3.374, second_fault_s=6.527,
              first_direction_gains={"arm2_joint3": 0.3},
              second_direction_gains={"arm1_joint2": -0.3}),
    # weak reversed elbow (-0.3) restored to +1 under a 21.5 N force, mass x1.42
    SweepCase(index=13, kind="restore", mass_scales=(1.415, 1.340),
              tool_force=ToolForce(arm_index=0, force_n=(-7.578, 13.979, -14.444),
                                   onset_s=1.113),
              first_fault_s=4.923, second_fault_s=8.121,
              first_direction_gains={"arm2_joint1": -1.0, "arm1_joint3": -0.3},
              second_direction_gains={}),
    # weak reversal of a shoulder at mass x0.64: the coupling once flipped the elbow
    SweepCase(index=89, kind="restore", mass_scales=(0.637, 1.491),
              tool_force=ToolForce(arm_index=0, force_n=(-6.292, -6.199, -1.900),
                                   onset_s=0.673),
              first_fault_s=3.944, second_fault_s=7.333,
              first_direction_gains={"arm1_joint2": -0.3}, second_direction_gains={}),
    # weak reversed elbow restored (-0.3 -> +1) under 24 N, masses x1.19 / x1.34: the
    # first wrong sample is larger than any 30 N force could make (5.0 deg before
    # the one-sample decision, 2.7 now)
    SweepCase(index=37, kind="restore", mass_scales=(1.192, 1.335),
              tool_force=ToolForce(arm_index=0, force_n=(9.535, 21.418, -6.118),
                                   onset_s=1.956),
              first_fault_s=3.031, second_fault_s=6.968,
              first_direction_gains={"arm2_joint3": -1.0, "arm1_joint3": -0.3},
              second_direction_gains={}),
    # seed 8: three joints reversed at once at mass x0.56; the neighbours' switch
    # steps flipped the healthy elbow of arm 1 twice (before the weighted tracking
    # and the significance rule for sign changes)
    SweepCase(index=84, kind="swap", mass_scales=(0.559, 0.873), tool_force=None,
              first_fault_s=4.103, second_fault_s=7.571,
              first_direction_gains={"arm2_joint3": -1.0},
              second_direction_gains={"arm1_joint2": -1.0, "arm1_joint1": -1.0,
                                      "arm2_joint1": -1.0}),
]


@pytest.mark.parametrize("case", WEAK_CASES, ids=lambda c: f"case{c.index}")
def test_former_weak_actuator_misses_now_meet_the_goals(case, sweep_config):
    r = evaluate(case, config=sweep_config)
    assert r["passed"] and passes(r, sweep_config.goals), r["events"]


@pytest.mark.parametrize("force", [(0.0, 0.0, 30.0), (30.0, 0.0, 0.0), (0.0, 30.0, 0.0),
                                   (0.0, 0.0, -30.0)])
@pytest.mark.parametrize("mass", [None, (0.5, 1.5), (1.5, 0.5)])
def test_no_false_switch_under_forces_and_mass_errors(force, mass, sweep_config):
    case = SweepCase(index=0, kind="none", mass_scales=mass,
                     tool_force=ToolForce(arm_index=0, force_n=force, onset_s=1.0),
                     first_fault_s=4.0, second_fault_s=6.0, first_direction_gains={},
                     second_direction_gains={})
    r = evaluate(case, config=sweep_config)
    assert r["diverged_at_s"] is None and r["false_switches"] == 0


@pytest.mark.slow
def test_large_sweep_including_weak_actuators(sweep_config):
    """200 cases with gains in {-1, -0.3, +0.3}: never lost, no false switch, goals met
    in >= 98 % (docs/direction-faults.md lists the misses)."""
    cases = draw_cases(200, 7, sweep_config)
    results = run_sweep(cases, ["proposed"], sweep_config, jobs=2)["proposed"]["results"]
    s = summary(results)
    assert s["diverged"] == 0
    assert s["false_switches"] == 0
    assert s["passed"] >= 0.98 * s["cases"]  # 198 / 200 measured (173 at first)


def _feed(est: DirectionEstimator, taus: np.ndarray, drives: np.ndarray, dt: float,
          reach_m: np.ndarray | None = None) -> list:
    """Drive the estimator with commanded torques and the torques the plant 'received'
    (unit inertia, no C dq + G): r[k] = (dq[k+1] - dq[k]) / dt. Returns b after each."""
    nv = taus.shape[1]
    dq, out, sent = np.zeros(nv), [], None
    reach = None if reach_m is None else (lambda: reach_m)
    for tau, drive in zip(taus, drives, strict=True):
        out.append(est.update(Reading(dq, np.eye(nv), np.zeros(nv), reach), sent).drive_gain)
        sent = SentCommand(tau)
        dq = dq + dt * drive
    out.append(est.update(Reading(dq, np.eye(nv), np.zeros(nv), reach), sent).drive_gain)
    return out


@pytest.mark.parametrize(("reach_m", "samples"), [(0.1, 1), (1.0, 2)])
def test_a_step_no_tool_force_can_make_is_decided_at_once(reach_m, samples):
    """A reversal under a 10 N*m command moves the unexplained torque by -20 N*m. With
    the tool 0.1 m from the joint no 30 N force (not even through a 50 % mass error)
    makes that: b flips on the first sample. At 1 m a force could: the usual test
    waits for a second sample."""
    dt, calm = 0.01, 12
    est = DirectionEstimator(1, 1, DirectionConfig(mode="robust"), dt)
    tau = 10.0 + 0.5 * (-1.0) ** np.arange(calm + 4)
    pi = np.r_[np.ones(calm), -np.ones(4)]
    b = np.array(_feed(est, tau[:, None], (pi * tau)[:, None], dt, np.array([reach_m])))[:, 0]
    # b[k] is the estimate after the measurement of period k - 1.
    assert np.all(b[:calm + 1] == 1.0)
    assert b[calm + samples] < 0.0 and np.all(b[calm + 1:calm + samples] > 0.0)


@pytest.mark.parametrize(("neighbour_nm", "reversal"), [
    ([0.0, 0.0, 0.0], True),
    ([20.0, 0.0, 20.0], True),
    ([-20.0, -40.0, -50.0], False),
], ids=["still", "swinging", "falling"])
def test_a_sign_change_must_be_significant_under_the_coupling(neighbour_nm, reversal):
    """Joint 0's unexplained torque falls by 5.85 N*m over three samples while its
    torque rises by 3.9 N*m: read as a slope, a reversal (b: 1 -> -0.5) that fits
    exactly. With joint 1 of the same arm still, or swinging (its leak cannot make a
    steady fall), that is evidence. If joint 1's torque falls by 50 N*m meanwhile,
    the inertia coupling of a mass error (|gain| ~ coupling_gate) explains the fall
    as well, -0.5 is not clear of 0, and b keeps its sign."""
    dt = 0.01
    est = DirectionEstimator(1, 2, DirectionConfig(mode="robust"), dt)
    calm = 12
    tau0 = np.r_[28.0 + 0.5 * (-1.0) ** np.arange(calm), 26.1, 28.9, 30.0]
    unexplained = np.r_[np.zeros(calm), 12.0, 7.8, 6.15]
    tau1 = np.r_[np.zeros(calm), neighbour_nm]
    taus = np.column_stack([tau0, tau1])
    drives = np.column_stack([tau0 + unexplained, tau1])
    b = np.array(_feed(est, taus, drives, dt))[:, 0]
    assert np.all(b[:-1] > 0.0)
    assert (b[-1] < 0.0) == reversal


def test_caution_coasts_a_weak_joint_and_caps_a_healthy_one():
    """Undecided and looking reversed: a joint whose gain 1/b amplifies beyond
    caution_coast_gain gets no torque, others at most caution_max_gain."""
    cfg = DirectionConfig(mode="robust")
    b = np.array([-0.3, 0.8, 1.0])
    np.testing.assert_array_equal(applied_gain(b, np.ones(3, dtype=bool), cfg),
                                  [0.0, cfg.caution_max_gain, 1.0])
    np.testing.assert_allclose(applied_gain(b, np.zeros(3, dtype=bool), cfg),
                               [-1.0 / 0.3, 1.25, 1.0])


def test_a_coasting_sample_is_no_direction_switch():
    """Zero gain asserts no direction: +1, 0, +1 is no switch; +1, 0, -1 is one."""
    gain = np.array([[1.0, 1.0], [0.0, 0.0], [1.0, -1.0], [1.0, -1.0], [-1.0, 0.0]])
    assert direction_switches(gain) == 2


@pytest.mark.parametrize("free_first", [True, False])
def test_an_event_with_torque_only_in_its_free_first_sample_is_no_evidence(free_first):
    """A coasting law leaves torque in an event's first sample only: with a differenced
    velocity that sample is free, so nothing can be fitted (a singular normal matrix
    stopped the law with LinAlgError on the issue-14 sensor model)."""
    command = np.array([2.0, 0.0, 0.0, 0.0])
    excess = np.array([1.0, 0.3, -0.2, 0.1])
    fit = fit_event(command, excess, np.zeros((4, 0)), DirectionConfig(mode="robust"), None,
                    free_first)
    if free_first:
        assert fit is None
    else:
        assert fit is not None and np.isfinite(fit.gain_change)
