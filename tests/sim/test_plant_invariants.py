"""The plant against the invariants of rigid-body dynamics, not against its own output."""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest

from dualarm_sim.implicit_friction import friction_velocity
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


def _free_arms(description):
    """The plant model without joint limits: stops take energy away by design."""
    from dualarm_description.model import build_model

    return build_model(dataclasses.replace(description, position_limits="ignore",
                                           velocity_limits="ignore"), plant=True)


def test_energy_is_conserved_without_friction_or_torque(description):
    arms = _free_arms(description)
    plant = MultiArmPlant(arms)
    plant.apply_faults(_no_faults(arms))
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
    from dualarm_description.model import build_model

    nominal = build_model(description)
    plant = build_model(description, plant=True)
    q, _ = _random_state(6)
    m_nom = pin.crba(nominal.model, nominal.model.createData(), q)
    m_pl = pin.crba(plant.model, plant.model.createData(), q)
    np.testing.assert_allclose(m_pl[:3, :3], m_nom[:3, :3])
    arm2_links = m_nom[3:, 3:] - np.diag(nominal.model.armature[3:])
    np.testing.assert_allclose(m_pl[3:, 3:] - np.diag(plant.model.armature[3:]),
                               1.2 * arm2_links, rtol=1e-12)


# (viscous N*m*s/rad, Coulomb N*m, eps rad/s) on every joint: tiny, the paper's, and the
# hostile values of issue 11 that the validator accepts (they drove RK4 to NaN).
FRICTION_CASES = {
    "tiny": (1e-9, 1e-9, 0.01),
    "paper": (0.2, 0.3, 0.01),
    "viscous_1000": (1000.0, 0.0, 0.01),
    "viscous_1e9": (1e9, 0.0, 0.01),
    "coulomb_1e6_eps_1e-12": (0.0, 1e6, 1e-12),
    "stiff_smooth_coulomb": (0.2, 300.0, 0.01),
    "largest_accepted": (1e12, 1e12, 1e-12),
}


@pytest.mark.parametrize("case", FRICTION_CASES, ids=list(FRICTION_CASES))
def test_friction_never_adds_energy(description, case):
    """With friction alone (no torque, no wrench, no stops) the energy may only fall, for
    any coefficient the validator accepts; the state stays finite."""
    fv, fc, eps = FRICTION_CASES[case]
    arms = _free_arms(description)
    plant = MultiArmPlant(arms)
    plant.apply_faults(_no_faults(arms, viscous_nm_s_rad=np.full(6, fv),
                                  coulomb_nm=np.full(6, fc), epsilon_rad_s=np.full(6, eps)))
    plant.reset(np.deg2rad([90.0, 20.0, -30.0, 45.0, -10.0, 60.0]),
                np.array([0.5, -0.3, 0.8, -0.2, 0.4, -0.6]))
    energy = [plant.energy_j()]
    for _ in range(100):  # 1 s
        assert plant.step(np.zeros(6), 0.01) is None
        assert np.all(np.isfinite(plant.q_rad)) and np.all(np.isfinite(plant.dq_rad_s))
        energy.append(plant.energy_j())
    rise = np.diff(energy)
    # RK4's own error on the conservative part (test above: 1e-6 over 5 s) is the slack.
    assert np.max(rise) <= 1e-9 * abs(energy[0]), f"energy rose by {np.max(rise):.3e} J"
    assert energy[-1] <= energy[0]


def test_implicit_friction_solves_the_backward_euler_condition(plant_arms):
    """The implicit sub-step's velocity u satisfies M (u - v_free) + h tau_f(u) = 0."""
    plant = MultiArmPlant(plant_arms)
    h = 1e-3
    for fv, fc, eps in [(1000.0, 0.3, 0.01), (0.2, 300.0, 0.01), (5.0, 30.0, 1e-4)]:
        plant.apply_faults(_no_faults(plant_arms, viscous_nm_s_rad=np.full(6, fv),
                                      coulomb_nm=np.full(6, fc), epsilon_rad_s=np.full(6, eps)))
        assert plant.implicit_friction(h)
        for _ in range(10):
            q, v_free = _random_state(6)
            m = pin.crba(plant.model, plant.data, q)
            m = np.triu(m) + np.triu(m, 1).T
            u = friction_velocity(m, v_free, h, plant.viscous, plant.coulomb, plant.inv_eps)
            residual = m @ (u - v_free) + h * plant.friction_nm(u)
            scale = np.abs(m @ v_free).max() + h * (fv + fc)
            assert np.abs(residual).max() <= 1e-9 * scale, (fv, fc, eps, residual)
            assert u @ m @ u <= v_free @ m @ v_free


def test_stiff_friction_follows_a_fine_rk4_reference(description):
    """The implicit path (first order) against RK4 on 50x finer sub-steps, where RK4 is
    stable: viscous 200 N*m*s/rad is stiff at 1 ms only."""
    arms = _free_arms(description)
    q_end = []
    for substep in (1e-3, 2e-5):
        plant = MultiArmPlant(arms, substep)
        plant.apply_faults(_no_faults(arms, viscous_nm_s_rad=np.full(6, 200.0),
                                      coulomb_nm=np.full(6, 0.3)))
        assert plant.implicit_friction(substep) == (substep == 1e-3)
        plant.reset(np.deg2rad([90.0, 20.0, -30.0, 90.0, 0.0, 0.0]),
                    np.array([1.0, -1.0, 0.5, 2.0, 0.0, -1.0]))
        for k in range(30):
            plant.step(np.array([20.0, 20.0, -20.0, -20.0, 5.0, 5.0]) * np.sin(k / 10), 0.01)
        q_end.append(plant.q_rad)
    np.testing.assert_allclose(q_end[0], q_end[1], atol=1e-4)
