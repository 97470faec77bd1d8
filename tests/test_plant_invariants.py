"""The plant against the invariants of rigid-body dynamics, not against its own output."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.scenario import FaultState

RNG = np.random.default_rng(20230607)


def _random_state(nv: int) -> tuple[np.ndarray, np.ndarray]:
    return RNG.uniform(-np.pi, np.pi, nv), RNG.uniform(-2.0, 2.0, nv)


def _no_faults(arms, **changes) -> FaultState:
    nv, k = arms.nv, arms.n_arms
    base = dict(direction_gain=np.ones(nv), viscous_nm_s_rad=np.zeros(nv),
                coulomb_nm=np.zeros(nv), epsilon_rad_s=np.full(nv, 0.01),
                wrench_world=np.zeros((k, 6)), mass_scale=np.full(k, np.nan))
    base.update(changes)
    return FaultState(**base)


def test_aba_inverts_rnea(plant_arms):
    model, data = plant_arms.model, plant_arms.model.createData()
    for _ in range(20):
        q, dq = _random_state(model.nv)
        ddq = RNG.uniform(-5.0, 5.0, model.nv)
        tau = pin.rnea(model, data, q, dq, ddq)
        np.testing.assert_allclose(pin.aba(model, data, q, dq, tau), ddq, atol=1e-9)


def test_plant_acceleration_includes_friction_and_direction(plant_arms):
    plant = MultiArmPlant(plant_arms)
    gain = np.array([-1.0, 1.0, 0.5, 1.0, 1.0, 1.0])
    plant.apply_faults(_no_faults(plant_arms, direction_gain=gain,
                                  viscous_nm_s_rad=np.full(6, 0.2), coulomb_nm=np.full(6, 0.3)))
    q, dq = _random_state(6)
    tau_cmd = RNG.uniform(-150.0, 150.0, 6)  # beyond the 100 N*m limit on purpose
    ddq = plant.acceleration(q, dq, plant.drive_torque_nm(tau_cmd))
    applied = gain * np.clip(tau_cmd, -100.0, 100.0)
    friction = 0.2 * dq + 0.3 * np.tanh(dq / 0.01)
    rnea = pin.rnea(plant.model, plant.model.createData(), q, dq, ddq)
    np.testing.assert_allclose(rnea, applied - friction, atol=1e-8)


def test_energy_is_conserved_without_friction_or_torque(plant_arms):
    plant = MultiArmPlant(plant_arms)
    plant.apply_faults(_no_faults(plant_arms))
    plant.reset(np.deg2rad([90.0, 20.0, -30.0, 45.0, -10.0, 60.0]), np.array(
        [0.5, -0.3, 0.8, -0.2, 0.4, -0.6]))
    e0 = plant.energy_j()
    for _ in range(500):  # 5 s
        plant.step(np.zeros(6), 0.01)
    drift = abs(plant.energy_j() - e0) / abs(e0)
    assert drift < 1e-6, f"relative energy drift {drift:.2e} over 5 s"


def test_dm_dt_minus_2c_is_skew_symmetric(nominal_arms):
    model, data = nominal_arms.model, nominal_arms.model.createData()
    for _ in range(20):
        q, dq = _random_state(model.nv)
        pin.computeCoriolisMatrix(model, data, q, dq)
        c = data.C.copy()
        # dM/dt = sum_i dM/dq_i dq_i, by central differences along dq.
        h = 1e-6
        m_plus = pin.crba(model, data, q + h * dq).copy()
        m_minus = pin.crba(model, data, q - h * dq).copy()
        m_plus = np.triu(m_plus) + np.triu(m_plus, 1).T
        m_minus = np.triu(m_minus) + np.triu(m_minus, 1).T
        n = (m_plus - m_minus) / (2 * h) - 2.0 * c
        np.testing.assert_allclose(n + n.T, 0.0, atol=1e-6)


def test_external_wrench_maps_through_the_tool_jacobian(plant_arms):
    plant = MultiArmPlant(plant_arms)
    wrench = np.zeros((2, 6))
    wrench[1, :3] = [0.0, 0.0, 10.0]
    plant.apply_faults(_no_faults(plant_arms, wrench_world=wrench))
    q, _ = _random_state(6)
    tau = plant.external_torque_nm(q)
    assert np.all(tau[:3] == 0.0), "a force on arm 2 must not move arm 1"
    # Virtual work: tau . dq = F . v_tool for any joint velocity.
    dq = RNG.uniform(-1.0, 1.0, 6)
    model, data = plant.model, plant.model.createData()
    pin.forwardKinematics(model, data, q, dq)
    pin.updateFramePlacements(model, data)
    v = pin.getFrameVelocity(model, data, plant_arms.tool_frame_ids[1],
                             pin.ReferenceFrame.LOCAL_WORLD_ALIGNED).linear
    assert tau @ dq == pytest.approx(10.0 * v[2], rel=1e-9, abs=1e-12)


def test_mass_scaling_scales_arm_two_only(description):
    from dualarm_sim.model import build_model

    nominal = build_model(description)
    plant = build_model(description, plant=True)
    q, _ = _random_state(6)
    m_nom = pin.crba(nominal.model, nominal.model.createData(), q)
    m_pl = pin.crba(plant.model, plant.model.createData(), q)
    np.testing.assert_allclose(m_pl[:3, :3], m_nom[:3, :3])
    arm2_links = m_nom[3:, 3:] - np.diag(nominal.model.armature[3:])
    np.testing.assert_allclose(m_pl[3:, 3:] - np.diag(plant.model.armature[3:]),
                               1.2 * arm2_links, rtol=1e-12)
