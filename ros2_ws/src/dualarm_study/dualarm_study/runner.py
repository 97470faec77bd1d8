"""One study, either runner: `run(spec, law) -> RunSamples`, headless or over the graph.

`run_laws` is the per-law loop both share: run each law, turn each run into its
metrics (phases, divergence, wall time, one real-time factor), then write
metrics.json, report.md and the figures into one folder.
"""

from __future__ import annotations

import dataclasses
import os
import platform
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import numpy as np

from .analysis.figures import write_figures
from .analysis.metrics import RunSamples, metrics_json_text, run_metrics
from .analysis.output_dir import prepare_output_dir
from .analysis.report import markdown_report
from .spec import StudySpec, check_laws

#: progress(sim time reached, s) of one run.
RunProgress = Callable[[float], None]
#: progress(law, sim time reached, duration) of a study.
StudyProgress = Callable[[str, float, float], None]


class Runner(Protocol):
    """Runs one law of a study; headless (experiment.HeadlessRunner) or over the node
    graph (graph_study.GraphRunner)."""

    def run(self, spec: StudySpec, law: str,
            progress: RunProgress | None = None) -> RunSamples:
        """The run of `law` over the spec's timeline."""

    def meta(self) -> dict:
        """What metrics.json's meta says about this runner beyond the study ({} if nothing)."""


def run_laws(spec: StudySpec, laws: Sequence[str], runner: Runner,
             out_dir: str | os.PathLike[str], progress: StudyProgress | None = None,
             figures: bool = True) -> dict:
    """Run each law; write metrics.json, report.md and the figures into out_dir.

    Raises:
        ConfigError: an unknown law (before anything runs), an --out that is not writable.
    """
    check_laws(list(laws))
    out = prepare_output_dir(out_dir)
    started = time.perf_counter()
    metrics: dict = {}
    runs: dict[str, RunSamples] = {}
    for law in laws:
        tick = None
        if progress is not None:
            def tick(t_s: float, _law: str = law) -> None:
                progress(_law, t_s, spec.duration_s)
        runs[law] = runner.run(spec, law, tick)
        metrics[law] = law_metrics(runs[law], spec)
    metrics["meta"] = {**study_meta(spec, laws, time.perf_counter() - started), **runner.meta()}
    write_outputs(metrics, out)
    if figures:
        write_figures(runs, list(spec.phases), out)
    return metrics


def law_metrics(run: RunSamples, spec: StudySpec) -> dict:
    """One law's entry of metrics.json: the phases' metrics, why and when it was lost, the
    wall time and the real-time factor (sim time over the loop's wall time). Saturation is
    measured against the robot's effort limits (its URDFs, the spec's model), headless and
    over the graph alike; metrics' paper default (100 N*m) is for a bag that names none."""
    if run.effort_limit_nm is None:
        run = dataclasses.replace(run, effort_limit_nm=spec.model.effort_limit_nm)
    out = run_metrics(run, spec.phases)
    out["divergence_reason"] = run.divergence_reason
    out["wall_time_s"] = run.wall_time_s
    loop_s = run.wall_time_s if run.loop_wall_time_s is None else run.loop_wall_time_s
    simulated_s = len(run.t_s) / spec.rate_hz
    out["realtime_factor"] = simulated_s / loop_s if loop_s and simulated_s else None
    if run.loop_wall_time_s is not None:
        out["loop_wall_time_s"] = run.loop_wall_time_s
    if run.bag is not None:
        out["bag"] = str(run.bag)
    return out


def study_meta(spec: StudySpec, laws: Sequence[str], wall_s: float) -> dict:
    import pinocchio

    c = spec.controller
    g = c.gains
    return {
        "scenario": str(spec.scenario_file),
        "controllers": list(laws),
        "gain_set": c.gain_set,
        "direction_mode": g.direction.mode,
        "rate_hz": spec.rate_hz,
        "parameters": {
            "alpha": g.alpha.tolist(), "sigma": g.sigma.tolist(), "lambda": g.lam.tolist(),
            "k": g.k.tolist(), "eta": g.eta.tolist(), "omega0_rad_s": g.omega0_rad_s,
            "ctc_kp": g.ctc_kp.tolist(), "ctc_kd": g.ctc_kd.tolist(),
        },
        "joint_names": list(spec.model.joint_names),
        "duration_s": spec.duration_s,
        "seed": None,  # the study is deterministic: no random numbers are drawn
        "wall_time_s": wall_s,
        "versions": {"python": platform.python_version(), "numpy": np.__version__,
                     "pinocchio": pinocchio.__version__},
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def write_outputs(metrics: dict, out_dir: str | os.PathLike[str]) -> None:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "metrics.json").write_text(metrics_json_text(metrics))
    (out / "report.md").write_text(markdown_report(metrics))
