"""The simulated multi-arm plant, integrated with fixed-step RK4.

    M(q) q'' + C(q, q') q' + G(q) + tau_f(q') = Pi * sat(tau) + J(q)^T w_ext

tau_f = F_v q' + F_c tanh(q' / eps) per joint; J is the tool frame's 6D Jacobian
in LOCAL_WORLD_ALIGNED (so w_ext = (force, torque) is expressed in world axes at
the tool origin); sat clips to the URDF effort limits; Pi is the per-joint
control-direction gain. Only the simulator sees Pi, the true masses and w_ext.

RK4 with 1 ms sub-steps: the smoothed Coulomb term is stiff (slope F_c / eps =
30 N*m*s/rad with the paper's numbers), and RK4's real stability bound
(h |lambda| < 2.78) keeps a 1 ms step well inside it once rotor inertia is present,
while being 4th-order accurate for the energy checks.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .model import MultiArmModel
from .scenario import FaultState

LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class MultiArmPlant:
    """State, faults and integration of the arms; pure Python over Pinocchio."""

    def __init__(self, arms: MultiArmModel, substep_s: float = 1e-3) -> None:
        if not substep_s > 0.0:
            raise ValueError(f"substep_s must be > 0, got {substep_s}")
        self.arms = arms
        self.model = arms.model
        self.data = self.model.createData()
        self.substep_s = float(substep_s)
        nv = self.model.nv
        self.q_rad = pin.neutral(self.model)
        self.dq_rad_s = np.zeros(nv)
        self.t_s = 0.0
        self.effort_limit_nm = arms.effort_limit_nm.copy()
        self.direction_gain = np.ones(nv)
        self.viscous = np.zeros(nv)
        self.coulomb = np.zeros(nv)
        self.inv_eps = np.full(nv, 100.0)
        self.wrench_world = np.zeros((arms.n_arms, 6))
        self._mass_scale = np.array([a.plant_mass_scale for a in arms.description.arms])
        self._wrenches: list[tuple[int, np.ndarray]] = []
        self._has_friction = False

    # -- state and faults -------------------------------------------------------------------
    def reset(self, q_rad: np.ndarray, dq_rad_s: np.ndarray | None = None,
              t_s: float = 0.0) -> None:
        self.q_rad = np.array(q_rad, dtype=float)
        self.dq_rad_s = np.zeros(self.model.nv) if dq_rad_s is None else np.array(dq_rad_s, float)
        self.t_s = float(t_s)

    def apply_faults(self, faults: FaultState) -> None:
        """Take a scenario fault state (NaN mass scale keeps the description's value)."""
        self.direction_gain = faults.direction_gain.astype(float).copy()
        self.viscous = faults.viscous_nm_s_rad.astype(float).copy()
        self.coulomb = faults.coulomb_nm.astype(float).copy()
        self.inv_eps = 1.0 / faults.epsilon_rad_s
        self.wrench_world = faults.wrench_world.astype(float).copy()
        self._wrenches = [(fid, w.copy()) for fid, w in
                          zip(self.arms.tool_frame_ids, self.wrench_world, strict=True)
                          if np.any(w)]
        self._has_friction = bool(np.any(self.viscous) or np.any(self.coulomb))
        scale = np.where(np.isnan(faults.mass_scale),
                         [a.plant_mass_scale for a in self.arms.description.arms],
                         faults.mass_scale)
        if not np.array_equal(scale, self._mass_scale):
            self.arms.set_mass_scales(scale)
            self._mass_scale = scale

    # -- dynamics ---------------------------------------------------------------------------
    def saturate(self, torque_nm: np.ndarray) -> np.ndarray:
        lim = self.effort_limit_nm
        return np.minimum(np.maximum(torque_nm, -lim), lim)

    def friction_nm(self, dq_rad_s: np.ndarray) -> np.ndarray:
        return self.viscous * dq_rad_s + self.coulomb * np.tanh(dq_rad_s * self.inv_eps)

    def external_torque_nm(self, q_rad: np.ndarray) -> np.ndarray:
        """J(q)^T w for each arm's tool wrench (world axes, applied at the tool origin)."""
        tau = np.zeros(self.model.nv)
        for frame_id, wrench in self._wrenches:
            jac = pin.computeFrameJacobian(self.model, self.data, q_rad, frame_id,
                                           LOCAL_WORLD_ALIGNED)
            tau += wrench @ jac
        return tau

    def acceleration(self, q: np.ndarray, dq: np.ndarray, drive_nm: np.ndarray) -> np.ndarray:
        """q'' for the actuator torque `drive_nm` = Pi * sat(tau), with friction and wrenches."""
        if self._has_friction:
            drive_nm = drive_nm - self.friction_nm(dq)
        if self._wrenches:
            drive_nm = drive_nm + self.external_torque_nm(q)
        return pin.aba(self.model, self.data, q, dq, drive_nm)

    def step(self, torque_cmd_nm: np.ndarray, duration_s: float) -> None:
        """Advance by `duration_s` holding the commanded torque (zero-order hold).

        The loop inlines `acceleration`: numpy call overhead, not ABA, dominates here.
        """
        n = max(1, int(round(duration_s / self.substep_s)))
        h = duration_s / n
        drive = self.drive_torque_nm(np.asarray(torque_cmd_nm, dtype=float))
        model, data, aba = self.model, self.data, pin.aba
        fv, fc, inv_eps = self.viscous, self.coulomb, self.inv_eps
        friction = self._has_friction
        wrenches = self._wrenches
        tanh = np.tanh

        def acc(q: np.ndarray, v: np.ndarray) -> np.ndarray:
            tau = drive - fv * v - fc * tanh(v * inv_eps) if friction else drive
            for frame_id, wrench in wrenches:
                tau = tau + wrench @ pin.computeFrameJacobian(model, data, q, frame_id,
                                                              LOCAL_WORLD_ALIGNED)
            return aba(model, data, q, v, tau)

        q, v = self.q_rad, self.dq_rad_s
        half = 0.5 * h
        sixth = h / 6.0
        for _ in range(n):
            a1 = acc(q, v)
            v2 = v + half * a1
            a2 = acc(q + half * v, v2)
            v3 = v + half * a2
            a3 = acc(q + half * v2, v3)
            v4 = v + h * a3
            a4 = acc(q + h * v3, v4)
            q = q + sixth * (v + 2.0 * (v2 + v3) + v4)
            v = v + sixth * (a1 + 2.0 * (a2 + a3) + a4)
        self.q_rad, self.dq_rad_s = q, v
        self.t_s += duration_s

    def drive_torque_nm(self, torque_cmd_nm: np.ndarray) -> np.ndarray:
        """What the actuators really apply: Pi * sat(tau) (simulator truth)."""
        return self.direction_gain * self.saturate(torque_cmd_nm)

    def energy_j(self) -> float:
        """Kinetic plus potential energy (rotor inertia included in the kinetic part)."""
        m = pin.crba(self.model, self.data, self.q_rad)
        m = np.triu(m) + np.triu(m, 1).T
        kinetic = 0.5 * self.dq_rad_s @ m @ self.dq_rad_s
        return float(kinetic + pin.computePotentialEnergy(self.model, self.data, self.q_rad))
