"""Headless closed loop: the very plant and law objects the nodes wrap, in one process.

The law is any dualarm_controller.laws.ControlLaw (the one law interface); the
plant is dualarm_sim's MultiArmPlant.

Each control period: measure (q, dq) -> law -> hold the torque over the period
while the plant integrates its sub-steps. The measurement and the torque applied
go through the description's sensor model (dualarm_sim.sensors), exactly as in the
simulator node. The simulator's truth (q, dq, fault state, true acceleration) is
logged and used by the metrics; the law never sees it.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from dualarm_controller.laws import ControlLaw
from dualarm_msgs_util.stamps import ns_to_s, period_ns_of
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.scenario import Timeline
from dualarm_sim.sensors import make_sensor


@dataclass(frozen=True)
class DivergenceLimits:
    """A run is declared lost past these (or on any non-finite number)."""

    max_abs_error_deg: float = 180.0
    max_abs_velocity_rad_s: float = 100.0


@dataclass
class StudyLog:
    """Samples at the control rate; arrays are (samples, K*n) stacked arm1-then-arm2."""

    law: str
    joint_names: list[str]
    n_arms: int
    t_s: np.ndarray
    q_rad: np.ndarray
    dq_rad_s: np.ndarray
    q_d_rad: np.ndarray
    torque_nm: np.ndarray
    direction_gain_true: np.ndarray
    true_disturbance: np.ndarray
    internals: dict[str, np.ndarray]
    diverged_at_s: float | None = None
    divergence_reason: str | None = None
    wall_time_s: float = 0.0
    meta: dict = field(default_factory=dict)
    #: The plant could not integrate (its fault, not the law's): the run stops there.
    plant_fault_at_s: float | None = None
    plant_fault_reason: str | None = None
    #: {"position": {joint: hits}, "velocity": {joint: hits}} over the run (plant truth).
    joint_limit_hits: dict | None = None

    @property
    def e_rad(self) -> np.ndarray:
        return self.q_rad - self.q_d_rad


def run_study(
    plant: MultiArmPlant,
    law: ControlLaw,
    timeline: Timeline,
    rate_hz: float,
    limits: DivergenceLimits | None = None,
    progress: Callable[[float], None] | None = None,
) -> StudyLog:
    """Run the timeline to its end, to divergence or to a plant fault; never raises on a
    lost arm."""
    limits = limits or DivergenceLimits()
    dt = 1.0 / rate_hz
    period_ns = period_ns_of(rate_hz)
    steps = int(round(timeline.duration_s * rate_hz))
    nv = plant.model.nv
    arrays = {k: np.full((steps, nv), np.nan) for k in
              ("q", "dq", "qd", "tau", "pi", "dist")}
    internals = {k: np.full((steps, nv), np.nan) for k in law.internal_names}
    t_log = np.array([ns_to_s(k * period_ns) for k in range(steps)])

    q_d, _, _ = timeline.reference.evaluate(0.0)
    plant.reset(q_d)  # at rest at q_d(0), as in the paper
    sensor = make_sensor(plant.arms.description.sensors, plant.arms.joint_names, dt)
    q_m, dq_m = sensor.measure(plant.q_rad, plant.dq_rad_s)
    law.reset(q_m, dq_m)
    max_err = np.deg2rad(limits.max_abs_error_deg)
    diverged_at, reason = None, None
    fault_at, fault = None, None
    phase = -2
    started = time.perf_counter()
    report_every = max(1, steps // 100)
    done = steps
    for k in range(steps):
        t = ns_to_s(k * period_ns)
        current = timeline.phase_index(t)
        if current != phase:
            plant.apply_faults(timeline.faults_at(t))
            phase = current
        q, dq = plant.q_rad, plant.dq_rad_s
        if k > 0:  # the reading at k = 0 was taken for the law's reset
            q_m, dq_m = sensor.measure(q, dq)
        q_d, dq_d, ddq_d = timeline.reference.evaluate(t)
        reason = _lost(q, dq, q_d, max_err, limits.max_abs_velocity_rad_s)
        if reason is None:
            tau = law.compute(q_m, dq_m, q_d, dq_d, ddq_d)
            reason = law.failure
        if reason is not None:
            diverged_at, done = t, k
            break
        applied = sensor.actuate(tau)
        drive = plant.drive_torque_nm(applied)
        arrays["q"][k], arrays["dq"][k], arrays["qd"][k] = q, dq, q_d
        arrays["tau"][k], arrays["pi"][k] = tau, plant.direction_gain
        for name in law.internal_names:
            internals[name][k] = law.internals[name]
        nominal = law.internals.get("nominal_accel")
        if nominal is not None:
            true_accel = plant.acceleration(q, dq, drive)
            arrays["dist"][k] = true_accel - nominal
        fault = plant.step(applied, dt)
        if fault is not None:
            fault_at, done = ns_to_s((k + 1) * period_ns), k + 1
            break
        if progress is not None and k % report_every == 0:
            progress(t)
    if progress is not None:
        progress(ns_to_s(done * period_ns))

    def cut(a: np.ndarray) -> np.ndarray:
        return a[:done]

    return StudyLog(
        law=law.name,
        joint_names=list(plant.arms.joint_names),
        n_arms=plant.arms.n_arms,
        t_s=t_log[:done],
        q_rad=cut(arrays["q"]),
        dq_rad_s=cut(arrays["dq"]),
        q_d_rad=cut(arrays["qd"]),
        torque_nm=cut(arrays["tau"]),
        direction_gain_true=cut(arrays["pi"]),
        true_disturbance=cut(arrays["dist"]),
        internals={k: cut(v) for k, v in internals.items()},
        diverged_at_s=diverged_at,
        divergence_reason=reason,
        wall_time_s=time.perf_counter() - started,
        plant_fault_at_s=fault_at,
        plant_fault_reason=fault,
        joint_limit_hits=plant.limit_hit_counts(),
    )


def lost_reason(q: np.ndarray, dq: np.ndarray, q_d: np.ndarray,
                limits: DivergenceLimits) -> str | None:
    """Why the run counts as lost at this sample, or None: the same test on every path."""
    return _lost(q, dq, q_d, np.deg2rad(limits.max_abs_error_deg), limits.max_abs_velocity_rad_s)


def _lost(q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, max_err_rad: float,
          max_vel: float) -> str | None:
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        return "non-finite joint state"
    worst = float(np.max(np.abs(q - q_d)))
    if worst > max_err_rad:
        return f"tracking error {np.rad2deg(worst):.0f} deg exceeds the divergence limit"
    if float(np.max(np.abs(dq))) > max_vel:
        return f"joint speed exceeds {max_vel:g} rad/s"
    return None
