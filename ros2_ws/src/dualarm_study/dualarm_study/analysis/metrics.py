"""Per-phase metrics of paper.md, from plain arrays sampled at the control rate.

The same function serves the headless study and (later) runs read back from bags,
so both produce the same `metrics.json`. Field names are a contract: other tools
read them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dualarm_sim.faults import SchedulePhase

RECOVERY_BAND_DEG = 1.0
RECOVERY_HOLD_S = 1.0
# The paper's effort limit, used when a run does not state its own.
DEFAULT_EFFORT_LIMIT_NM = 100.0
# A torque within this fraction of the limit counts as saturated.
SATURATION_FRACTION = 0.999


@dataclass(frozen=True)
class PhaseSpan:
    name: str
    t_start_s: float
    t_end_s: float
    direction_change: bool  # the actuator directions change at t_start_s


def phase_spans(schedule: Sequence[SchedulePhase], joint_names: Sequence[str],
                end_s: float) -> list[PhaseSpan]:
    """The study's phases from its fault schedule, as the scenario node sends it (or as
    faults.schedule_phases reads it from the timeline): each entry lasts until the next
    onset, the last until `end_s`; entries without a phase name (the defaults between
    phases) are none. A phase after t = 0 changes direction when its gains differ from
    those of the entry before it."""
    by_onset: dict[float, SchedulePhase] = {}
    for entry in sorted(schedule, key=lambda e: (e.onset_s, e.index)):
        by_onset[entry.onset_s] = entry  # a message received twice counts once
    entries = [by_onset[t] for t in sorted(by_onset)]
    spans = []
    before: dict[str, float] | None = None
    for i, entry in enumerate(entries):
        gains = {j: entry.direction_gains.get(j, 1.0) for j in joint_names}
        changed = before is not None and gains != before and entry.onset_s > 0
        before = gains
        if entry.phase:
            end = entries[i + 1].onset_s if i + 1 < len(entries) else end_s
            spans.append(PhaseSpan(entry.phase, entry.onset_s, end, changed))
    return spans


@dataclass(frozen=True)
class RunSamples:
    """One run, as every path gives it (the headless closed loop, the graph's collector, a
    bag): (samples, K*n) arrays stacked arm1-then-arm2 at the control rate, angles in rad."""

    t_s: np.ndarray
    e_rad: np.ndarray
    e_s_rad: np.ndarray
    torque_nm: np.ndarray
    n_arms: int
    nussbaum_gain: np.ndarray | None = None
    eso_disturbance: np.ndarray | None = None
    true_disturbance: np.ndarray | None = None
    diverged_at_s: float | None = None
    q_rad: np.ndarray | None = None
    q_d_rad: np.ndarray | None = None
    joint_names: tuple[str, ...] = ()
    effort_limit_nm: np.ndarray | float | None = None
    #: {"t_s", "reason"} when the plant could not integrate (the run stops; not the law's).
    plant_fault: dict | None = None
    #: {"position": {joint: hits}, "velocity": {joint: hits}}: joints reaching a URDF limit.
    joint_limit_hits: dict | None = None
    law: str = ""
    #: Why the run was declared lost at diverged_at_s (the law's failure or the limits).
    divergence_reason: str | None = None
    dq_rad_s: np.ndarray | None = None
    #: The plant's true control-direction gain Pi (the simulator's truth, not the law's).
    direction_gain: np.ndarray | None = None
    #: Every internal signal the law published, by name (e_s, nussbaum_gain, ...).
    internals: Mapping[str, np.ndarray] = field(default_factory=dict)
    #: Wall time of the run (s); the loop's alone when start-up is part of it (a graph).
    wall_time_s: float | None = None
    loop_wall_time_s: float | None = None
    #: The bag the run was recorded to, if it was.
    bag: Path | None = None


def longest_saturation_s(t_s: np.ndarray, torque_nm: np.ndarray,
                         limit_nm: np.ndarray | float) -> float:
    """Longest run of consecutive samples with a joint at its effort limit (s)."""
    if t_s.size == 0:
        return 0.0
    dt = float(np.median(np.diff(t_s))) if t_s.size > 1 else 0.0
    at_limit = np.abs(torque_nm) >= SATURATION_FRACTION * np.asarray(limit_nm)
    best = 0
    for column in at_limit.T:
        run = 0
        for hit in column:
            run = run + 1 if hit else 0
            best = max(best, run)
    return best * dt


def direction_switches(gain: np.ndarray) -> int:
    """How many times the sign of the applied direction gain changed, over all joints.
    A zero gain (the joint coasts while the estimator is undecided) asserts no
    direction: it neither starts nor ends a switch."""
    count = 0
    for column in np.sign(gain[np.all(np.isfinite(gain), axis=1)]).T:
        signs = column[column != 0.0]
        count += int(np.sum(signs[1:] != signs[:-1]))
    return count


def _per_arm(values: np.ndarray, n_arms: int) -> list[list[float]]:
    return [list(map(float, row)) for row in np.asarray(values).reshape(n_arms, -1)]


def recovery_time_s(t_s: np.ndarray, e_rad: np.ndarray, onset_s: float,
                    end_s: float) -> float | None:
    """Time from onset until every |e| stays below 1 deg for 1 s; None if never within end_s."""
    mask = (t_s >= onset_s - 1e-12) & (t_s < end_s - 1e-12)
    t = t_s[mask]
    if t.size == 0:
        return None
    inside = np.all(np.abs(np.rad2deg(e_rad[mask])) < RECOVERY_BAND_DEG, axis=1)
    # Walk back from the end: start of the last run of samples inside the band.
    dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    run_start = None
    for i in range(t.size):
        if inside[i]:
            if run_start is None:
                run_start = i
            if t[i] - t[run_start] + dt >= RECOVERY_HOLD_S - 1e-9:
                return float(t[run_start] - onset_s)
        else:
            run_start = None
    return None


def phase_metrics(run: RunSamples, phase: PhaseSpan) -> dict:
    """The metrics of one phase; phases the run never reached have null values."""
    n_arms = run.n_arms
    end = phase.t_end_s
    if run.diverged_at_s is not None:
        end = min(end, run.diverged_at_s)
    mask = (run.t_s >= phase.t_start_s - 1e-12) & (run.t_s < end - 1e-12)
    out: dict = {"name": phase.name, "t_start": phase.t_start_s, "t_end": phase.t_end_s,
                 "samples": int(mask.sum()),
                 "reached": bool(mask.any()),
                 "direction_change": phase.direction_change}
    if not mask.any():
        out.update({k: None for k in ("rms_error_deg", "max_abs_error_deg", "rms_sync_error_deg",
                                      "peak_torque_nm", "recovery_s", "chattering_nm",
                                      "nussbaum_gain_end", "eso_rms_error",
                                      "saturation_max_s", "direction_switches")})
        return out
    e = np.rad2deg(run.e_rad[mask])
    es = np.rad2deg(run.e_s_rad[mask])
    tau = run.torque_nm[mask]
    nv = e.shape[1]
    n = nv // n_arms
    out["rms_error_deg"] = _per_arm(np.sqrt(np.mean(e**2, axis=0)), n_arms)
    out["max_abs_error_deg"] = _per_arm(np.max(np.abs(e), axis=0), n_arms)
    # RMS over samples and arms of each joint's e_s (for two arms: RMS of e1 - e2).
    out["rms_sync_error_deg"] = list(map(float, np.sqrt(np.mean(
        es.reshape(-1, n_arms, n) ** 2, axis=(0, 1)))))
    out["peak_torque_nm"] = _per_arm(np.max(np.abs(tau), axis=0), n_arms)
    out["recovery_s"] = (recovery_time_s(run.t_s, run.e_rad, phase.t_start_s, end)
                         if phase.direction_change else None)
    limit = DEFAULT_EFFORT_LIMIT_NM if run.effort_limit_nm is None else run.effort_limit_nm
    out["saturation_max_s"] = longest_saturation_s(run.t_s[mask], tau, limit)
    first = np.argmax(mask)
    # Sign changes inside the phase and at its start (the sample before it included).
    out["direction_switches"] = (direction_switches(
        run.nussbaum_gain[max(first - 1, 0): first + int(mask.sum())])
        if run.nussbaum_gain is not None else None)
    prev = run.torque_nm[max(first - 1, 0): first + int(mask.sum())]
    out["chattering_nm"] = float(np.mean(np.abs(np.diff(prev, axis=0)))) if len(prev) > 1 else 0.0
    if run.nussbaum_gain is not None and np.all(np.isfinite(run.nussbaum_gain[mask][-1])):
        out["nussbaum_gain_end"] = _per_arm(run.nussbaum_gain[mask][-1], n_arms)
    else:
        out["nussbaum_gain_end"] = None
    if run.eso_disturbance is not None and run.true_disturbance is not None:
        err = run.eso_disturbance[mask] - run.true_disturbance[mask]
        ok = np.all(np.isfinite(err), axis=1)
        out["eso_rms_error"] = (_per_arm(np.sqrt(np.mean(err[ok] ** 2, axis=0)), n_arms)
                                if ok.any() else None)
    else:
        out["eso_rms_error"] = None
    return out


def run_metrics(run: RunSamples, phases: Sequence[PhaseSpan]) -> dict:
    """`{"phases": [...], "diverged_at_s": ..., "plant_fault": ..., "joint_limit_hits": ...}`
    for one controller (the last two are None where the run does not know them)."""
    return {"phases": [phase_metrics(run, p) for p in phases],
            "diverged_at_s": run.diverged_at_s,
            "plant_fault": run.plant_fault,
            "joint_limit_hits": run.joint_limit_hits}


def worst(values: list[list[float]] | list[float] | None) -> float | None:
    """Largest entry of a nested per-arm list (None stays None)."""
    if values is None:
        return None
    return float(np.max(np.asarray(values, dtype=float)))


def finite_or_none(value: Any) -> Any:
    """`value` with every non-finite number (a plant blow-up's inf, a NaN) as None, in
    nested dicts, lists and tuples: JSON has no such numbers, and one of them must not
    cost a run the rest of its metrics."""
    if isinstance(value, Mapping):
        return {k: finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_or_none(v) for v in value]
    if isinstance(value, float | np.floating) and not math.isfinite(value):
        return None
    return value


def metrics_json_text(metrics: Mapping[str, Any]) -> str:
    """The text of metrics.json: non-finite numbers are null (finite_or_none)."""
    return json.dumps(finite_or_none(metrics), indent=2, allow_nan=False) + "\n"
