"""A sweep's cases: drawn up front from one seed, and each as the scenario node's
parameters (the timeline a run takes, or a file `dualarm study --scenario` reruns)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dualarm_msgs_util.config import WILDCARD_NODE, parameter_file_text
from dualarm_sim.scenario import SCENARIO_TREE, Timeline, timeline_from_parameters

from .config import SweepConfig
from .robots import robot_of


def make_case(rng: np.random.Generator, index: int, config: SweepConfig) -> dict:
    """One random case. The order of the draws is part of the seed's meaning: changing
    it changes every sweep that was ever reported for a seed."""
    robot = robot_of(config)
    joints = robot.joint_names
    n_arms = len(robot.arm_names)
    mass = ([float(rng.uniform(*config.mass_scale)) for _ in range(n_arms)]
            if rng.random() < config.mass_probability else None)
    wrench = None
    if rng.random() < config.force_probability:
        v = rng.normal(size=3)
        v = v / np.linalg.norm(v) * rng.uniform(*config.force_magnitude_n)
        wrench = {"arm": int(rng.integers(n_arms)), "force_n": v.tolist(),
                  "t_s": float(rng.uniform(*config.force_onset_s))}
    t1 = float(rng.uniform(*config.first_fault_s))
    t2 = t1 + float(rng.uniform(*config.second_fault_after_s))

    def pick() -> dict[str, float]:
        k = min(int(rng.choice(config.joint_count_choices)), len(joints))
        chosen = rng.choice(len(joints), size=k, replace=False)
        return {joints[j]: float(rng.choice(config.fault_gain_choices)) for j in chosen}

    kind = str(rng.choice(config.kind_choices))
    s1 = {} if kind == "none" else pick()
    s2 = {} if kind in ("restore", "none") else pick()
    if kind == "cumulative":
        s2 = s1 | s2
    return {"id": index, "kind": kind, "mass": mass, "wrench": wrench,
            "t1": t1, "t2": t2, "s1": s1, "s2": s2}


def draw_cases(n: int, seed: int, config: SweepConfig) -> list[dict]:
    if n < 1:
        raise ValueError(f"--cases must be at least 1, got {n}")
    rng = np.random.default_rng(seed)
    return [make_case(rng, i, config) for i in range(n)]


def case_parameters(case: dict, config: SweepConfig, with_direction: bool = True) -> dict:
    """The case as the scenario node's parameters (what `--case K` writes to a file)."""
    arm_names = robot_of(config).arm_names
    wrench = case["wrench"]
    events = {0.0: "start", case["t1"]: "fault1", case["t2"]: "fault2"}
    if wrench:
        events[wrench["t_s"]] = events.get(wrench["t_s"], "force")
    times = sorted(events) + [config.duration_s]
    phases: dict[str, dict] = {}
    for k in range(len(times) - 1):
        t = times[k]
        ph: dict = {"t_start_s": t, "t_end_s": times[k + 1]}
        if case["mass"]:
            ph["mass_scale"] = dict(zip(arm_names, case["mass"], strict=True))
        if wrench and t >= wrench["t_s"]:
            ph["wrench"] = {arm_names[wrench["arm"]]: {"force_n": list(wrench["force_n"])}}
        if with_direction:
            if t >= case["t2"]:
                ph["direction"] = dict(case["s2"])
            elif t >= case["t1"]:
                ph["direction"] = dict(case["s1"])
        phases[f"p{k}_{events[t]}"] = ph
    return {"duration_s": config.duration_s, "reference": config.reference,
            "defaults": {"friction": {"default": config.friction}}, "phases": phases}


def case_timeline(case: dict, config: SweepConfig, with_direction: bool = True) -> Timeline:
    robot = robot_of(config)
    return timeline_from_parameters(case_parameters(case, config, with_direction),
                                    f"<case {case['id']}>", robot.joint_names,
                                    robot.arm_names)


def write_case_scenario(case: dict, config: SweepConfig, path: str | os.PathLike[str],
                        seed: int | None = None) -> Path:
    """Case K as a scenario file `dualarm study --scenario FILE` reruns."""
    out = Path(path)
    header = [f"# dualarm sweep case {case['id']}" + (f" (seed {seed})" if seed is not None
                                                      else "") + f", kind {case['kind']}",
              f"# drawn with {config.source}; rerun: dualarm study --scenario {out}",
              f"# first fault at {case['t1']:.3f} s: {case['s1'] or 'none'}",
              f"# second fault at {case['t2']:.3f} s: {case['s2'] or 'none'}"]
    # Under `/**`, as config/study_paper.yaml: nodes started with the file get the timeline.
    body = parameter_file_text({WILDCARD_NODE: {SCENARIO_TREE: case_parameters(case, config)}},
                               out)
    try:
        if out.parent != Path(""):
            out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("\n".join(header) + "\n" + body)
    except OSError as exc:
        raise OSError(f"{out}: cannot write the scenario file ({exc.strerror or exc})") from None
    return out


def mass_error(case: dict) -> float:
    """The largest |plant mass factor - 1| of the case's arms (0: no mass error)."""
    return max((abs(m - 1.0) for m in case["mass"]), default=0.0) if case["mass"] else 0.0


def force_n(case: dict) -> float:
    w = case["wrench"]
    return float(np.linalg.norm(w["force_n"])) if w else 0.0
