"""The headless runner: a StudySpec's plant and law in one process, without middleware.

`dualarm study --headless`, the sweep, the tests and the benchmarks run the same
objects the nodes wrap (closed_loop), from the same StudySpec as the graph runner.
"""

from __future__ import annotations

from dataclasses import dataclass

from dualarm_controller.laws import make_law
from dualarm_sim.plant import DEFAULT_SUBSTEP_S, MultiArmPlant

from .analysis.metrics import RunSamples
from .closed_loop import DivergenceLimits, run_study
from .runner import RunProgress
from .spec import StudySpec


@dataclass(frozen=True)
class HeadlessRunner:
    """runner.Runner in this process: the plant's physics sub-step and the divergence
    limits are its own (the graph's simulator has its own substep_s)."""

    substep_s: float = DEFAULT_SUBSTEP_S
    limits: DivergenceLimits | None = None

    def run(self, spec: StudySpec, law: str, progress: RunProgress | None = None) -> RunSamples:
        """One run of `law` over the spec's timeline: a plant model of its own, the spec's
        nominal model for the law."""
        config = spec.law_config(law)
        plant = MultiArmPlant(spec.plant_model(), substep_s=self.substep_s)
        control = make_law(law, spec.model, config.gains, config.dt_s)
        return run_study(plant, control, spec.timeline, config.rate_hz, self.limits, progress)

    def meta(self) -> dict:
        return {}
