"""Randomised sweep of actuator-direction faults in the headless runner.

Each case: a 12 s run of the paper's reference with friction, optionally plant mass
errors (x0.5..1.5 per arm) and a tool force (5..30 N, random direction, switched on
before the faults), then two direction events: at t1 a set of joints gets gains in
{-1, -0.3, +0.3}; at t2 they are restored, swapped for another set, or added to
(cumulative). "none" cases have no direction fault at all (false-switch check).

Per event: recovery (every |e| inside the band for 1 s; the band is 1 deg, or the
fault-free run's own worst error + margin when a large force keeps even that out of
1 deg), peak |e|, longest saturation, and false switches (sign changes on joints
whose actuator was never reversed). Used by tests/test_direction_faults.py.

    .venv/bin/python bench/bench_direction_sweep.py [--cases 200] [--seed 7] [--jobs 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from multiprocessing import Pool

import numpy as np

from dualarm_controller.gains import load_controller_config
from dualarm_controller.laws import make_law
from dualarm_msgs_util.analysis.metrics import (
    RECOVERY_BAND_DEG,
    RECOVERY_HOLD_S,
    direction_switches,
    longest_saturation_s,
)
from dualarm_sim.model import build_model, load_description
from dualarm_sim.plant import MultiArmPlant
from dualarm_sim.scenario import timeline_from_parameters
from dualarm_sim.study import run_study

DURATION_S = 12.0
FAULT_GAINS = (-1.0, -1.0, -0.3, 0.3)
KINDS = ("restore", "swap", "cumulative", "none")
BAND_MARGIN_DEG = 0.25
GOAL_RECOVERY_S = 0.6
GOAL_PEAK_DEG = 5.0
GOAL_SATURATION_S = 0.2
FRICTION = {"viscous_nm_s_rad": 0.2, "coulomb_nm": 0.3, "epsilon_rad_s": 0.01}
REFERENCE = {"offset_deg": [90.0, 0.0, 0.0], "amplitude_deg": [30.0] * 3,
             "frequency_hz": [0.1] * 3}

_DESCRIPTION = load_description()
_ARMS = build_model(_DESCRIPTION)


def make_case(rng: np.random.Generator, index: int,
              fault_gains: tuple[float, ...] = FAULT_GAINS) -> dict:
    """One random case (plain data, so it pickles and prints)."""
    joints = _ARMS.joint_names
    mass = [float(rng.uniform(0.5, 1.5)) for _ in range(2)] if rng.random() < 0.5 else None
    wrench = None
    if rng.random() < 0.5:
        v = rng.normal(size=3)
        v = v / np.linalg.norm(v) * rng.uniform(5.0, 30.0)
        wrench = {"arm": int(rng.integers(2)), "force_n": v.tolist(),
                  "t_s": float(rng.uniform(0.5, 2.5))}
    t1 = float(rng.uniform(3.0, 5.0))
    t2 = t1 + float(rng.uniform(2.5, 4.0))

    def pick() -> dict[str, float]:
        k = int(rng.choice([1, 1, 1, 2, 3]))
        chosen = rng.choice(len(joints), size=k, replace=False)
        return {joints[j]: float(rng.choice(fault_gains)) for j in chosen}

    kind = str(rng.choice(KINDS))
    s1 = {} if kind == "none" else pick()
    s2 = {} if kind in ("restore", "none") else pick()
    if kind == "cumulative":
        s2 = s1 | s2
    return {"id": index, "kind": kind, "mass": mass, "wrench": wrench,
            "t1": t1, "t2": t2, "s1": s1, "s2": s2}


def case_timeline(case: dict, with_direction: bool = True):
    """The scenario of a case, as the scenario node's parameters would give it."""
    times = sorted({0.0, case["t1"], case["t2"]}
                   | ({case["wrench"]["t_s"]} if case["wrench"] else set())) + [DURATION_S]
    phases = {}
    for k in range(len(times) - 1):
        t = times[k]
        ph: dict = {"t_start_s": t, "t_end_s": times[k + 1]}
        if case["mass"]:
            ph["mass_scale"] = dict(zip(_DESCRIPTION.arm_names, case["mass"], strict=True))
        w = case["wrench"]
        if w and t >= w["t_s"]:
            ph["wrench"] = {_DESCRIPTION.arm_names[w["arm"]]: {"force_n": w["force_n"]}}
        if with_direction:
            if t >= case["t2"]:
                ph["direction"] = case["s2"]
            elif t >= case["t1"]:
                ph["direction"] = case["s1"]
        phases[f"p{k}"] = ph
    params = {"duration_s": DURATION_S, "reference": REFERENCE,
              "defaults": {"friction": {"default": FRICTION}}, "phases": phases}
    return timeline_from_parameters(params, f"<case {case['id']}>", _ARMS.joint_names,
                                    _DESCRIPTION.arm_names)


def run_timeline(timeline, mode: str, law_name: str = "proposed"):
    """Headless run with the repository's controller config, direction mode overridden."""
    cfg = load_controller_config(None, _ARMS.n_arms, _ARMS.n_joints, law=law_name)
    gains = dataclasses.replace(cfg.gains,
                                direction=dataclasses.replace(cfg.gains.direction, mode=mode))
    plant = MultiArmPlant(build_model(_DESCRIPTION, plant=True))
    law = make_law(law_name, build_model(_DESCRIPTION), gains, cfg.dt_s)
    return run_study(plant, law, timeline, cfg.rate_hz)


def recovery_in_band(t_s: np.ndarray, e_deg: np.ndarray, onset_s: float, end_s: float,
                     band_deg: float) -> float | None:
    """Time from onset until every |e| stays below band_deg for the hold time."""
    idx = np.flatnonzero((t_s >= onset_s - 1e-12) & (t_s < end_s - 1e-12))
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
        if t_s[i] - t_s[start] + dt >= RECOVERY_HOLD_S - 1e-9:
            return float(t_s[start] - onset_s)
    return None


def evaluate(case: dict, mode: str = "robust", law_name: str = "proposed") -> dict:
    """Run one case; per event recovery (s), peak (deg); saturation and false switches."""
    log = run_timeline(case_timeline(case), mode, law_name)
    ref = None
    if case["wrench"] or case["mass"]:
        ref = run_timeline(case_timeline(case, with_direction=False), mode, law_name)
    t, e = log.t_s, np.rad2deg(log.e_rad)
    gain = log.internals["nussbaum_gain"]
    never_reversed = np.all(log.direction_gain_true > 0.0, axis=0)
    events = []
    for onset, end in ((case["t1"], case["t2"]), (case["t2"], DURATION_S)):
        changed = case["kind"] != "none"
        if log.diverged_at_s is not None and log.diverged_at_s < end:
            events.append({"recovery_s": None, "peak_deg": None, "changed": changed})
            continue
        window = (t >= onset) & (t < end)
        band = RECOVERY_BAND_DEG
        if ref is not None:
            ref_window = (ref.t_s >= onset) & (ref.t_s < end)
            band = max(band, float(np.max(np.abs(np.rad2deg(ref.e_rad[ref_window]))))
                       + BAND_MARGIN_DEG)
        events.append({"recovery_s": recovery_in_band(t, e, onset, end, band),
                       "peak_deg": float(np.max(np.abs(e[window]))), "band_deg": band,
                       "changed": changed})
    return {
        "case": case, "mode": mode, "law": law_name, "events": events,
        "diverged_at_s": log.diverged_at_s,
        "saturation_max_s": longest_saturation_s(t, log.torque_nm, _ARMS.effort_limit_nm),
        "false_switches": direction_switches(gain[:, never_reversed]),
    }


def passes(result: dict) -> bool:
    """The goals of issue 5 for one case."""
    if result["diverged_at_s"] is not None or result["false_switches"]:
        return False
    if result["saturation_max_s"] > GOAL_SATURATION_S:
        return False
    return all(ev["recovery_s"] is not None and ev["recovery_s"] <= GOAL_RECOVERY_S
               and ev["peak_deg"] < GOAL_PEAK_DEG for ev in result["events"])


def _evaluate(args: tuple[dict, str]) -> dict:
    return evaluate(*args)


def sweep(cases: list[dict], mode: str, jobs: int) -> list[dict]:
    with Pool(jobs) as pool:
        return pool.map(_evaluate, [(c, mode) for c in cases])


def summary(results: list[dict]) -> dict:
    """Worst recovery, worst peak, longest saturation over all cases (inf if lost)."""
    rec = [ev["recovery_s"] for r in results for ev in r["events"]]
    peak = [ev["peak_deg"] for r in results for ev in r["events"]]
    return {
        "cases": len(results),
        "passed": sum(passes(r) for r in results),
        "diverged": sum(r["diverged_at_s"] is not None for r in results),
        "false_switches": sum(r["false_switches"] for r in results),
        "worst_recovery_s": max(np.inf if x is None else x for x in rec),
        "worst_peak_deg": max(np.inf if x is None else x for x in peak),
        "longest_saturation_s": max(r["saturation_max_s"] for r in results),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=200)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--verbose", action="store_true", help="print every failing case")
    args = parser.parse_args()
    rng = np.random.default_rng(args.seed)
    cases = [make_case(rng, i) for i in range(args.cases)]
    print(f"{args.cases} cases, seed {args.seed}, {DURATION_S:g} s each, controller 100 Hz")
    print("| mode | cases | passed | diverged | false switches | worst recovery (s) "
          "| worst peak (deg) | longest saturation (s) | wall (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for mode in ("robust", "paper"):
        started = time.perf_counter()
        results = sweep(cases, mode, args.jobs)
        s = summary(results)
        print(f"| {mode} | {s['cases']} | {s['passed']} | {s['diverged']} | "
              f"{s['false_switches']} | {s['worst_recovery_s']:.2f} | "
              f"{s['worst_peak_deg']:.1f} | {s['longest_saturation_s']:.2f} | "
              f"{time.perf_counter() - started:.0f} |")
        if args.verbose and mode == "robust":
            for r in results:
                if not passes(r):
                    c = r["case"]
                    print("  FAIL", c["id"], c["kind"], c["s1"], c["s2"], c["mass"],
                          c["wrench"] and round(float(np.linalg.norm(c["wrench"]["force_n"])), 1),
                          [(ev["recovery_s"], ev["peak_deg"] and round(ev["peak_deg"], 2))
                           for ev in r["events"]], r["saturation_max_s"], r["false_switches"])


if __name__ == "__main__":
    main()
