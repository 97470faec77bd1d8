"""One case run headless with one law and scored against the sweep's goals, and the
summary of a law's results (its sweep.json entry)."""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from dualarm_sim.scenario import Timeline

from ..analysis.metrics import (
    RECOVERY_BAND_DEG,
    RECOVERY_HOLD_S,
    RunSamples,
    direction_switches,
    longest_saturation_s,
)
from ..experiment import HeadlessRunner
from .cases import NO_DIRECTION_FAULT, SweepCase, case_timeline
from .config import Goals, SweepConfig, load_sweep_config
from .robots import robot_of

#: Matches the end of a sample window despite float sums of period stamps.
TIME_EPS_S = 1e-12
#: The hold time is met when the run inside the band is this close to it.
HOLD_EPS_S = 1e-9
#: The keys of each law's entry in sweep.json: a contract other tools read.
SUMMARY_KEYS = ("cases", "passed", "diverged", "false_switches", "worst_recovery_s",
                "worst_peak_deg", "wall_time_s")


def run_timeline(timeline: Timeline, config: SweepConfig, law: str, mode: str) -> RunSamples:
    """One headless run with the sweep's files, direction mode overridden (each run's
    plant gets a model of its own: its mass faults change the inertias)."""
    return HeadlessRunner().run(robot_of(config).spec_for(mode).with_timeline(timeline), law)


def recovery_in_band(t_s: np.ndarray, e_deg: np.ndarray, onset_s: float, end_s: float,
                     band_deg: float) -> float | None:
    """Time from onset until every |e| stays below band_deg for the hold time."""
    idx = np.flatnonzero((t_s >= onset_s - TIME_EPS_S) & (t_s < end_s - TIME_EPS_S))
    if idx.size == 0:
        return None
    dt = float(t_s[1] - t_s[0])
    inside = np.all(np.abs(e_deg[idx]) < band_deg, axis=1)
    start = None
    for i, ok in zip(idx, inside, strict=True):
        if not ok:
            start = None
            continue
        start = i if start is None else start
        if t_s[i] - t_s[start] + dt >= RECOVERY_HOLD_S - HOLD_EPS_S:
            return float(t_s[start] - onset_s)
    return None


def evaluate(case: SweepCase, law: str = "proposed", mode: str = "robust",
             config: SweepConfig | None = None) -> dict:
    """Run one case with one law; per event recovery (s) and peak (deg), the longest
    saturation and false switches."""
    config = config or load_sweep_config()
    started = time.perf_counter()
    run = run_timeline(case_timeline(case, config), config, law, mode)
    ref = None
    if case.tool_force is not None or case.mass_scales is not None:
        # A case without direction faults is its own fault-free run.
        ref = run if not case.has_direction_faults else run_timeline(
            case_timeline(case, config, with_direction=False), config, law, mode)
    t, e = run.t_s, np.rad2deg(run.e_rad)
    events = []
    for onset, end in case.event_windows(config.duration_s):
        changed = case.kind != NO_DIRECTION_FAULT
        if run.diverged_at_s is not None and run.diverged_at_s < end:
            events.append({"recovery_s": None, "peak_deg": None, "changed": changed})
            continue
        window = (t >= onset) & (t < end)
        band = RECOVERY_BAND_DEG
        if ref is not None:
            ref_window = (ref.t_s >= onset) & (ref.t_s < end)
            band = max(band, float(np.max(np.abs(np.rad2deg(ref.e_rad[ref_window]))))
                       + config.goals.band_margin_deg)
        events.append({"recovery_s": recovery_in_band(t, e, onset, end, band),
                       "peak_deg": float(np.max(np.abs(e[window]))), "band_deg": band,
                       "changed": changed})
    gain = run.nussbaum_gain
    never_reversed = np.all(run.direction_gain > 0.0, axis=0)
    result = {
        "case": case, "mode": mode, "law": law, "events": events,
        "diverged_at_s": run.diverged_at_s,
        "saturation_max_s": longest_saturation_s(t, run.torque_nm, robot_of(config)
                                                 .effort_limit_nm),
        "false_switches": 0 if gain is None else direction_switches(gain[:, never_reversed]),
        "wall_time_s": time.perf_counter() - started,
    }
    result["passed"] = passes(result, config.goals)
    return result


def passes(result: dict, goals: Goals | None = None) -> bool:
    """The goals of issue 5 for one case."""
    goals = goals or load_sweep_config().goals
    if result["diverged_at_s"] is not None or result["false_switches"]:
        return False
    if result["saturation_max_s"] > goals.saturation_s:
        return False
    return all(ev["recovery_s"] is not None and ev["recovery_s"] <= goals.recovery_s
               and ev["peak_deg"] < goals.peak_deg for ev in result["events"])


def summary(results: Sequence[dict], wall_time_s: float | None = None) -> dict:
    """The sweep.json entry of one law (JSON has no infinity: a worst value that was
    never reached, as when a case never recovered or diverged, is null)."""
    rec = [ev["recovery_s"] for r in results for ev in r["events"]]
    peak = [ev["peak_deg"] for r in results for ev in r["events"]]

    def worst(values: list[float | None]) -> float | None:
        return None if not values or any(v is None for v in values) else max(values)

    return {
        "cases": len(results),
        "passed": sum(bool(r["passed"]) for r in results),
        "diverged": sum(r["diverged_at_s"] is not None for r in results),
        "false_switches": sum(r["false_switches"] for r in results),
        "worst_recovery_s": worst(rec),
        "worst_peak_deg": worst(peak),
        "wall_time_s": (sum(r["wall_time_s"] for r in results) if wall_time_s is None
                        else wall_time_s),
    }


def longest_saturation(results: Sequence[dict]) -> float:
    return max((r["saturation_max_s"] for r in results), default=0.0)

