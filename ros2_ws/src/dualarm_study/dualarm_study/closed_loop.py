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

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dualarm_controller.laws import ControlLaw
from dualarm_msgs_util.stamps import ns_to_s, period_ns_of
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.scenario import Timeline
from dualarm_sim.sensors import make_sensor

from .analysis.metrics import RunSamples


@dataclass(frozen=True)
class DivergenceLimits:
    """A run is declared lost past these (or on any non-finite number)."""

    max_abs_error_deg: float = 180.0
    max_abs_velocity_rad_s: float = 100.0


def run_study(
    plant: MultiArmPlant,
    law: ControlLaw,
    timeline: Timeline,
    rate_hz: float,
    limits: DivergenceLimits | None = None,
    progress: Callable[[float], None] | None = None,
) -> RunSamples:
    """Run the timeline to its end, to divergence or to a plant fault; never raises on a
    lost arm. The samples' wall time is the loop's."""
    limits = limits or DivergenceLimits()
    dt = 1.0 / rate_hz
    period_ns = period_ns_of(rate_hz)
    steps = int(round(timeline.duration_s * rate_hz))
    nv = plant.model.nv
    arrays = {k: np.full((steps, nv), np.nan) for k in
              ("q", "dq", "qd", "tau", "pi", "dist")}
    internals = {k: np.full((steps, nv), np.nan) for k in law.internal_names}
    q_log, dq_log, qd_log, tau_log, pi_log, dist_log = (
        arrays[k] for k in ("q", "dq", "qd", "tau", "pi", "dist"))
    internal_logs = [(name, internals[name]) for name in law.internal_names]
    max_vel = limits.max_abs_velocity_rad_s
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
        reason = _lost(q, dq, q_d, max_err, max_vel)
        if reason is None:
            tau = law.compute(q_m, dq_m, q_d, dq_d, ddq_d)
            reason = law.failure
        if reason is not None:
            diverged_at, done = t, k
            break
        applied = sensor.actuate(tau)
        q_log[k], dq_log[k], qd_log[k] = q, dq, q_d
        tau_log[k], pi_log[k] = tau, plant.direction_gain
        values = law.internals
        for name, log in internal_logs:
            log[k] = values[name]
        nominal = values.get("nominal_accel")
        if nominal is not None:
            true_accel = plant.acceleration(q, dq, plant.drive_torque_nm(applied))
            np.subtract(true_accel, nominal, out=dist_log[k])
        fault = plant.step(applied, dt)
        if fault is not None:
            fault_at, done = ns_to_s((k + 1) * period_ns), k + 1
            break
        if progress is not None and k % report_every == 0:
            progress(t)
    if progress is not None:
        progress(ns_to_s(done * period_ns))

    wall_s = time.perf_counter() - started
    internals = {k: v[:done] for k, v in internals.items()}
    q, q_d = arrays["q"][:done], arrays["qd"][:done]
    return RunSamples(
        t_s=t_log[:done], e_rad=q - q_d, e_s_rad=internals["e_s"],
        torque_nm=arrays["tau"][:done], n_arms=plant.arms.n_arms,
        nussbaum_gain=internals.get("nussbaum_gain"),
        eso_disturbance=internals.get("eso_disturbance"),
        true_disturbance=arrays["dist"][:done], diverged_at_s=diverged_at, q_rad=q, q_d_rad=q_d,
        joint_names=tuple(plant.arms.joint_names),
        plant_fault=None if fault is None else {"t_s": fault_at, "reason": fault},
        joint_limit_hits=plant.limit_hit_counts(), law=law.name, divergence_reason=reason,
        dq_rad_s=arrays["dq"][:done], direction_gain=arrays["pi"][:done], internals=internals,
        wall_time_s=wall_s)


def lost_reason(q: np.ndarray, dq: np.ndarray, q_d: np.ndarray,
                limits: DivergenceLimits) -> str | None:
    """Why the run counts as lost at this sample, or None: the same test on every path."""
    return _lost(q, dq, q_d, np.deg2rad(limits.max_abs_error_deg), limits.max_abs_velocity_rad_s)


def _lost(q: np.ndarray, dq: np.ndarray, q_d: np.ndarray, max_err_rad: float,
          max_vel: float) -> str | None:
    # The usual sample, in two reductions: a NaN or inf anywhere fails one of the
    # comparisons, so a non-finite state (or reference) goes on to the full test below.
    worst, speed = float(np.max(np.abs(q - q_d))), float(np.max(np.abs(dq)))
    if worst <= max_err_rad and speed <= max_vel and worst + speed < math.inf:
        return None
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
        return "non-finite joint state"
    if worst > max_err_rad:
        return f"tracking error {np.rad2deg(worst):.0f} deg exceeds the divergence limit"
    if speed > max_vel:
        return f"joint speed exceeds {max_vel:g} rad/s"
    return None
