"""The plant refuses what it cannot honour, holds the URDF's joint limits, and reports its
own faults as plant faults (issue 11, items 1, 6 and 11)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pinocchio as pin
import pytest

from dualarm_description.model import build_model, description_from_parameters, load_description
from dualarm_msgs_util.config import ConfigError, Fields, node_parameters
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.scenario import apply_fault_fields, healthy_faults
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.runner import law_metrics
from dualarm_study.spec import load_spec

from ..conftest import CONFIG, REPO
from ..graph.scenarios import paper_first_phase

JOINTS = [f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)]
ARMS = ["arm1", "arm2"]
#: The RRR URDF's limits (urdf/rrr_arm.urdf).
URDF_Q_LIMIT_RAD = 6.2832
URDF_DQ_LIMIT_RAD_S = 10.0


def _description_with(**limits: str):
    params = node_parameters(CONFIG / "dualarm.yaml", "simulator")["description"]
    params["joint_limits"] = limits
    return description_from_parameters(params, str(CONFIG / "dualarm.yaml"))


def _run_flat_out(description, seconds: float = 5.0) -> MultiArmPlant:
    """1e12 N*m on every joint (the drive saturates it to 100 N*m) for `seconds`."""
    plant = MultiArmPlant(build_model(description, plant=True))
    plant.apply_faults(healthy_faults(6, 2))
    plant.reset(np.deg2rad([90.0, 0.0, 0.0, 90.0, 0.0, 0.0]))
    for _ in range(int(round(seconds * 100))):
        assert plant.step(np.full(6, 1e12), 0.01) is None
    return plant


def test_a_huge_command_is_held_by_the_urdf_limits(description):
    """Issue 11 item 6: the joints reached 540 rad/s and |q| 3,900 rad."""
    plant = MultiArmPlant(build_model(description, plant=True))
    plant.apply_faults(healthy_faults(6, 2))
    plant.reset(np.deg2rad([90.0, 0.0, 0.0, 90.0, 0.0, 0.0]))
    worst_q = worst_dq = 0.0
    for _ in range(500):
        plant.step(np.full(6, 1e12), 0.01)
        worst_q = max(worst_q, float(np.max(np.abs(plant.q_rad))))
        worst_dq = max(worst_dq, float(np.max(np.abs(plant.dq_rad_s))))
    assert worst_q <= URDF_Q_LIMIT_RAD + 1e-12, worst_q
    assert worst_dq <= URDF_DQ_LIMIT_RAD_S * (1 + 1e-9), worst_dq
    hits = plant.limit_hit_counts()
    assert all(hits["position"][j] >= 1 for j in JOINTS), hits
    assert all(hits["velocity"][j] >= 1 for j in JOINTS), hits
    # Resting against its stop a joint counts one hit, not one per sub-step.
    assert max(hits["position"].values()) < 10, hits


def test_the_limit_policy_comes_from_the_description():
    free = _run_flat_out(_description_with(position="ignore", velocity="ignore"), 2.0)
    assert np.max(np.abs(free.dq_rad_s)) > URDF_DQ_LIMIT_RAD_S
    assert not any(free.limit_hits["position"]) and not any(free.limit_hits["velocity"])
    speed_only = _run_flat_out(_description_with(position="ignore", velocity="clamp"), 2.0)
    assert np.max(np.abs(speed_only.q_rad)) > URDF_Q_LIMIT_RAD
    assert np.max(np.abs(speed_only.dq_rad_s)) <= URDF_DQ_LIMIT_RAD_S * (1 + 1e-9)
    with pytest.raises(ConfigError, match=r"description\.joint_limits\.position.*stop, ignore"):
        _description_with(position="soft")
    with pytest.raises(ConfigError, match=r"description\.joint_limits\.speed"):
        _description_with(speed="clamp")


def test_a_stop_does_not_inject_energy(description):
    """Freely swinging arms (no friction, no torque) that strike their stops: the energy
    never rises above its start (RK4's error is the slack) and each strike takes some."""
    plant = MultiArmPlant(build_model(description, plant=True))
    plant.apply_faults(healthy_faults(6, 2))
    plant.reset(np.deg2rad([90.0, 20.0, -30.0, 45.0, -10.0, 60.0]),
                np.array([0.5, -0.3, 0.8, -0.2, 0.4, -0.6]))
    e0 = plant.energy_j()
    energy = [e0]
    for _ in range(500):
        plant.step(np.zeros(6), 0.01)
        energy.append(plant.energy_j())
    assert sum(plant.limit_hits["position"]) >= 2
    assert max(energy) <= e0 + 1e-6 * abs(e0)
    assert energy[-1] < e0 - 1e-3 * abs(e0)  # the strikes were inelastic


@pytest.mark.parametrize("entry, field", [
    ({"friction": {"default": {"viscous_nm_s_rad": 1e13}}}, "friction.default.viscous_nm_s_rad"),
    ({"friction": {"arm1_joint2": {"coulomb_nm": 2e12}}}, "friction.arm1_joint2.coulomb_nm"),
    ({"friction": {"default": {"epsilon_rad_s": 1e-13}}}, "friction.default.epsilon_rad_s"),
    ({"mass_scale": {"arm2": 1e4}}, "mass_scale.arm2"),
    ({"mass_scale": {"arm1": 1e-4}}, "mass_scale.arm1"),
])
def test_a_fault_the_plant_cannot_honour_is_refused_by_name(entry, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        apply_fault_fields(Fields(entry, "/scenario/faults"), healthy_faults(6, 2), JOINTS, ARMS)


def test_massless_links_without_rotor_inertia_are_refused_at_load(tmp_path):
    """Issue 11 item 11: a joint that moves no mass made the law 'diverge'."""
    urdf = (REPO / "urdf" / "rrr_arm.urdf").read_text()
    start = urdf.index('<link name="link3">')
    end = urdf.index("</link>", start) + len("</link>")
    (tmp_path / "urdf").mkdir()
    (tmp_path / "urdf" / "massless.urdf").write_text(
        urdf[:start] + '<link name="link3"/>' + urdf[end:])
    (tmp_path / "config").mkdir()
    config = tmp_path / "config" / "dualarm.yaml"
    config.write_text((CONFIG / "dualarm.yaml").read_text()
                      .replace("urdf/rrr_arm.urdf", "urdf/massless.urdf")
                      .replace("rotor_inertia_kgm2: 0.1", "rotor_inertia_kgm2: 0.0"))
    description = load_description(config)
    with pytest.raises(ConfigError) as err:
        build_model(description)
    text = str(err.value)
    for needle in (str(config), "description.arm1", "not positive definite", "arm1_joint3",
                   "link3", "massless.urdf", "rotor_inertia_kgm2"):
        assert needle in text, text
    # With rotor inertia the same links are fine: the drive's rotor carries the joint.
    build_model(dataclasses.replace(description, arms=tuple(
        dataclasses.replace(a, rotor_inertia_kgm2=0.1) for a in description.arms)))


def _nan_gravity() -> pin.Motion:
    return pin.Motion(np.array([0.0, 0.0, np.nan]), np.zeros(3))


def test_a_non_finite_step_is_a_plant_fault_that_keeps_the_last_state(plant_arms):
    """Defence in depth: a plant broken from outside (here a NaN gravity) reports a fault,
    keeps its last finite state and serves on."""
    plant = MultiArmPlant(plant_arms)
    plant.apply_faults(healthy_faults(6, 2))
    plant.reset(np.deg2rad([90.0, 20.0, -30.0, 90.0, 0.0, 0.0]), np.full(6, 0.1))
    assert plant.step(np.zeros(6), 0.01) is None
    q, dq = plant.q_rad.copy(), plant.dq_rad_s.copy()
    gravity = pin.Motion(plant.model.gravity)
    plant.model.gravity = _nan_gravity()
    reason = plant.step(np.zeros(6), 0.01)
    assert reason is not None and "non-finite" in reason and "t = 0.010 s" in reason
    np.testing.assert_array_equal(plant.q_rad, q)
    np.testing.assert_array_equal(plant.dq_rad_s, dq)
    assert plant.t_s == pytest.approx(0.02)
    plant.model.gravity = gravity
    assert plant.step(np.zeros(6), 0.01) is None and plant.fault is None


@pytest.mark.parametrize("friction", [
    "{viscous_nm_s_rad: 1000.0, coulomb_nm: 0.0}",
    "{viscous_nm_s_rad: 0.0, coulomb_nm: 1.0e6, epsilon_rad_s: 1.0e-12}",
], ids=["viscous_1000", "coulomb_1e6"])
def test_hostile_friction_is_not_blamed_on_the_law(tmp_path, friction):
    """Issue 11 item 1: 'proposed diverged at t = 0.01 s' (the plant went to NaN)."""
    spec = load_spec(paper_first_phase(tmp_path, friction=friction),
                     controller=CONFIG / "controller.yaml")
    log = HeadlessRunner().run(spec, "proposed")
    metrics = law_metrics(log, spec)
    assert metrics["plant_fault"] is None
    assert log.diverged_at_s is None, log.divergence_reason
    assert np.all(np.isfinite(log.q_rad)) and len(log.t_s) == 50
    json.dumps(metrics, allow_nan=False)


def test_a_plant_fault_in_the_headless_study_is_reported_as_such(tmp_path):
    spec = load_spec(paper_first_phase(
        tmp_path, friction="{viscous_nm_s_rad: 0.2, coulomb_nm: 0.3}"),
        controller=CONFIG / "controller.yaml")
    config = spec.law_config("proposed")
    from dualarm_controller.laws import make_law
    from dualarm_study.closed_loop import run_study

    plant = MultiArmPlant(spec.plant_model())
    plant.model.gravity = _nan_gravity()  # broken from outside, after the load checks
    law = make_law("proposed", spec.model, config.gains, config.dt_s)
    log = run_study(plant, law, spec.timeline, config.rate_hz)
    metrics = law_metrics(log, spec)
    assert metrics["plant_fault"]["t_s"] == pytest.approx(0.01)
    assert "non-finite" in metrics["plant_fault"]["reason"]
    assert metrics["diverged_at_s"] is None and metrics["divergence_reason"] is None
    assert np.all(np.isfinite(log.q_rad))


def test_a_graph_run_takes_limit_hits_and_plant_faults_from_the_simulator_events():
    from dualarm_msgs_util import topics
    from dualarm_study.analysis.assemble import RunAssembler

    run = RunAssembler(JOINTS, 2)
    for text in (topics.study_event_json("joint_limit", 0.5, joint="arm1_joint2",
                                         kind="position", count=1),
                 topics.study_event_json("joint_limit", 1.7, joint="arm1_joint2",
                                         kind="position", count=4),
                 topics.study_event_json("joint_limit", 0.9, joint="arm2_joint1",
                                         kind="velocity", count=1),
                 topics.study_event_json("plant_fault", 2.0, reason="the state became "
                                                                    "non-finite")):
        run.add_event(text)
    hits = run.joint_limit_hits
    assert hits["position"]["arm1_joint2"] == 4 and hits["velocity"]["arm2_joint1"] == 1
    assert sum(hits["position"].values()) + sum(hits["velocity"].values()) == 5
    assert run.plant_fault == {"t_s": 2.0, "reason": "the state became non-finite"}
    assert run.diverged_at_s is None  # a plant fault is no divergence of the law
