"""Assemble and run the study headlessly: description + timeline + plant + law -> metrics.

Used by `dualarm study --headless`, the tests and the benchmarks, so every path
runs the same objects with the same configuration files.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dualarm_controller.gains import ControllerConfig, load_controller_config
from dualarm_controller.laws import LAWS, make_law
from dualarm_msgs_util.config import DEFAULT_DESCRIPTION_FILE, DEFAULT_SCENARIO_FILE, resolve_path
from dualarm_sim.model import Description, build_model, load_description
from dualarm_sim.plant import DEFAULT_SUBSTEP_S, MultiArmPlant
from dualarm_sim.scenario import Timeline, load_timeline

from .analysis.figures import write_figures
from .analysis.metrics import PhaseSpan, RunSamples, run_metrics
from .analysis.output_dir import prepare_output_dir
from .analysis.report import markdown_report
from .closed_loop import DivergenceLimits, StudyLog, run_study


@dataclass(frozen=True)
class StudySetup:
    description: Description
    timeline: Timeline
    scenario_path: Path


def load_setup(scenario: str | os.PathLike[str] | None = None,
               description: str | os.PathLike[str] | None = None) -> StudySetup:
    desc = load_description(description or DEFAULT_DESCRIPTION_FILE)
    nominal = build_model(desc)
    path = resolve_path(scenario or DEFAULT_SCENARIO_FILE)
    timeline = load_timeline(path, nominal.joint_names, desc.arm_names)
    return StudySetup(desc, timeline, path)


def run_controller(setup: StudySetup, law_name: str, config: ControllerConfig,
                   progress: Callable[[float], None] | None = None,
                   substep_s: float = DEFAULT_SUBSTEP_S,
                   limits: DivergenceLimits | None = None) -> StudyLog:
    """One headless run of `law_name` over the setup's timeline."""
    plant = MultiArmPlant(build_model(setup.description, plant=True), substep_s=substep_s)
    law = make_law(law_name, build_model(setup.description), config.gains, config.dt_s)
    return run_study(plant, law, setup.timeline, config.rate_hz, limits, progress)


def phase_spans(timeline: Timeline) -> list[PhaseSpan]:
    spans = []
    for i, p in enumerate(timeline.phases):
        before = timeline.phases[i - 1].faults if i > 0 else timeline.defaults
        if p.t_start_s > 0 and (i == 0 or timeline.phases[i - 1].t_end_s < p.t_start_s):
            before = timeline.defaults
        changed = p.t_start_s > 0 and not np.array_equal(before.direction_gain,
                                                         p.faults.direction_gain)
        spans.append(PhaseSpan(p.name, p.t_start_s, p.t_end_s, changed))
    return spans


def log_samples(log: StudyLog) -> RunSamples:
    ints = log.internals
    return RunSamples(
        t_s=log.t_s, e_rad=log.e_rad, e_s_rad=ints["e_s"], torque_nm=log.torque_nm,
        n_arms=log.n_arms, nussbaum_gain=ints.get("nussbaum_gain"),
        eso_disturbance=ints.get("eso_disturbance") if "eso_disturbance" in ints else None,
        true_disturbance=log.true_disturbance, diverged_at_s=log.diverged_at_s,
        q_rad=log.q_rad, q_d_rad=log.q_d_rad, joint_names=tuple(log.joint_names),
        plant_fault=(None if log.plant_fault_at_s is None else
                     {"t_s": log.plant_fault_at_s, "reason": log.plant_fault_reason}),
        joint_limit_hits=log.joint_limit_hits,
    )


def controller_metrics(log: StudyLog, timeline: Timeline) -> dict:
    out = run_metrics(log_samples(log), phase_spans(timeline))
    out["divergence_reason"] = log.divergence_reason
    out["wall_time_s"] = log.wall_time_s
    out["realtime_factor"] = (float(log.t_s[-1] + (log.t_s[1] - log.t_s[0])) / log.wall_time_s
                              if len(log.t_s) > 1 and log.wall_time_s > 0 else None)
    return out


def study_meta(setup: StudySetup, config: ControllerConfig, wall_s: float,
               controllers: Sequence[str]) -> dict:
    import pinocchio

    g = config.gains
    return {
        "scenario": str(setup.scenario_path),
        "controllers": list(controllers),
        "gain_set": config.gain_set,
        "direction_mode": g.direction.mode,
        "rate_hz": config.rate_hz,
        "parameters": {
            "alpha": g.alpha.tolist(), "sigma": g.sigma.tolist(), "lambda": g.lam.tolist(),
            "k": g.k.tolist(), "eta": g.eta.tolist(), "omega0_rad_s": g.omega0_rad_s,
            "ctc_kp": g.ctc_kp.tolist(), "ctc_kd": g.ctc_kd.tolist(),
        },
        "joint_names": build_model(setup.description).joint_names,
        "duration_s": setup.timeline.duration_s,
        "seed": None,  # the study is deterministic: no random numbers are drawn
        "wall_time_s": wall_s,
        "versions": {"python": platform.python_version(), "numpy": np.__version__,
                     "pinocchio": pinocchio.__version__},
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def headless_study(
    controllers: Sequence[str],
    out_dir: str | os.PathLike[str],
    scenario: str | os.PathLike[str] | None = None,
    description: str | os.PathLike[str] | None = None,
    controller_config: str | os.PathLike[str] | None = None,
    gain_set: str | None = None,
    progress: Callable[[str, float, float], None] | None = None,
    figures: bool = True,
    direction_mode: str | None = None,
) -> dict:
    """Run each controller; write `metrics.json`, `report.md` and figures into out_dir."""
    for name in controllers:
        if name not in LAWS:
            raise ValueError(f"unknown controller '{name}' (known: {', '.join(LAWS)})")
    setup = load_setup(scenario, description)
    arms = build_model(setup.description)
    prepare_output_dir(out_dir)
    started = time.perf_counter()
    metrics: dict = {}
    samples: dict = {}
    config = None
    for name in controllers:
        config = load_controller_config(controller_config, arms.n_arms, arms.n_joints,
                                        gain_set=gain_set, law=name,
                                        direction_mode=direction_mode)
        tick = None
        if progress is not None:
            def tick(t: float, _name: str = name) -> None:
                progress(_name, t, setup.timeline.duration_s)
        log = run_controller(setup, name, config, tick)
        metrics[name] = controller_metrics(log, setup.timeline)
        samples[name] = log_samples(log)
    assert config is not None
    metrics["meta"] = study_meta(setup, config, time.perf_counter() - started, controllers)
    write_outputs(metrics, out_dir)
    if figures:
        write_figures(samples, phase_spans(setup.timeline), out_dir)
    return metrics


def write_outputs(metrics: dict, out_dir: str | os.PathLike[str]) -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n")
    (out / "report.md").write_text(markdown_report(metrics))
