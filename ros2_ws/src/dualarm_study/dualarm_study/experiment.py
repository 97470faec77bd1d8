"""The headless runner: a StudySpec's plant and law in one process, without middleware.

`dualarm study --headless`, the sweep, the tests and the benchmarks run the same
objects the nodes wrap (closed_loop), from the same StudySpec as the graph runner:
the plant's sub-step and the divergence limits are the spec's, as the simulator node's
and the graph's collector's are.
"""

from __future__ import annotations

from dataclasses import dataclass

from dualarm_controller.laws import ControlLaw, make_law
from dualarm_sim.plant import MultiArmPlant

from .analysis.metrics import RunSamples
from .closed_loop import run_study
from .runner import RunProgress
from .spec import StudySpec


@dataclass(frozen=True)
class HeadlessRunner:
    """runner.Runner in this process: everything it runs with comes from the spec."""

    def build(self, spec: StudySpec, law: str) -> tuple[MultiArmPlant, ControlLaw]:
        """The plant (a model of its own, the spec's sub-step) and the law (the spec's
        nominal model, `law`'s configuration) of one run."""
        config = spec.law_config(law)
        plant = MultiArmPlant(spec.plant_model(), substep_s=spec.simulator.substep_s)
        return plant, make_law(law, spec.model, config.gains, config.dt_s)

    def run(self, spec: StudySpec, law: str, progress: RunProgress | None = None) -> RunSamples:
        """One run of `law` over the spec's timeline."""
        plant, control = self.build(spec, law)
        return run_study(plant, control, spec.timeline, spec.rate_hz, spec.limits, progress)

    def meta(self) -> dict:
        return {}
