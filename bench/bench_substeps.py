"""Plant sub-step by accuracy: max |dq| against a fine RK4 reference, cost, and what the
paper study's metrics would do.

    .venv/bin/python bench/bench_substeps.py [--laws proposed,ssmc,ctc] [--repeats 3]
        [--substeps-ms 2.5,3.333,5] [--rk4-friction-stiffness-max X]

Runs the paper study closed loop (the law reacts to the plant it sees) once per
sub-step and compares the joint trajectory q at every control sample with the same
study integrated at REFERENCE_SUBSTEP_S, until the reference loses the arm ("to s").
The budget (issue 13) is 0.001 deg; the plant's default sub-step
(dualarm_sim.plant.DEFAULT_SUBSTEP_S) should be the cheapest that meets it for every law.
Cost is the median over `--repeats` runs of the plant's step per 10 ms control period
and of the loop's real-time factor. Last, the paper study's worst-joint RMS / max error
per phase at the cheapest sub-step within budget against the default (issue 13: no
metric may move by more than 0.01 deg), and the largest such move at every sub-step,
over the phases that end before the reference loses the arm.

A sub-step h whose friction stiffness h * max(F_v + F_c / eps) / min(rotor inertia)
exceeds dualarm_sim.plant.RK4_FRICTION_STIFFNESS_MAX goes to the first-order implicit
friction path; `--rk4-friction-stiffness-max` sets that bound in this process only, to
measure what RK4 would do there (the paper's friction: 302 /s, so 1.0 allows up to 3.3 ms).
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from dualarm_sim import plant as plant_module
from dualarm_sim.plant import DEFAULT_SUBSTEP_S, MultiArmPlant
from dualarm_study.analysis.metrics import RunSamples, worst
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.runner import law_metrics
from dualarm_study.spec import StudySpec, load_spec

#: The reference integration: RK4 at 0.1 ms.
REFERENCE_SUBSTEP_S = 1e-4
#: Issue 13's accuracy budget on the joint trajectory (deg).
BUDGET_DEG = 1e-3
#: Issue 13's bound on any metric of the paper study (deg).
METRIC_BUDGET_DEG = 1e-2
#: Sub-steps tried (ms): 10 / n for n = 10, 5, 4, 3, 2, 1 sub-steps per 10 ms period.
SUBSTEPS_MS = (1.0, 2.0, 2.5, 10.0 / 3.0, 5.0, 10.0)
#: Once the reference's tracking error passes this (deg) the law has lost the arm (CTC
#: after a reversal): the motion from there is chaotic, its differences measure the
#: loop's sensitivity, not the integrator, so the comparison stops there.
LOST_ERROR_DEG = 20.0
#: The metrics compared, worst joint per phase (deg).
METRICS = ("rms_error_deg", "max_abs_error_deg")


class PlantTimer:
    """Wall time spent in MultiArmPlant.step (class-wide, so HeadlessRunner's plant counts)."""

    def __init__(self) -> None:
        self.spent_s = 0.0
        inner = MultiArmPlant.step

        def timed(plant: MultiArmPlant, *args, **kwargs):
            started = time.perf_counter()
            try:
                return inner(plant, *args, **kwargs)
            finally:
                self.spent_s += time.perf_counter() - started

        MultiArmPlant.step = timed  # type: ignore[method-assign]


def phase_metrics(run: RunSamples, spec: StudySpec) -> dict[str, list[float | None]]:
    """Worst joint per phase for each of METRICS (None: lost before that phase)."""
    phases = law_metrics(run, spec)["phases"]
    return {m: [worst(p[m]) for p in phases] for m in METRICS}


def largest_move(a: dict, b: dict, phases: int) -> float:
    """The largest |a - b| over METRICS and the first `phases` phases both have (deg)."""
    moves = [abs(x - y) for m in METRICS
             for x, y in zip(a[m][:phases], b[m][:phases], strict=True)
             if x is not None and y is not None]
    return max(moves, default=0.0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laws", default="proposed,ssmc,ctc")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default=None)
    parser.add_argument("--substeps-ms", default=",".join(f"{ms:g}" for ms in SUBSTEPS_MS),
                        help="sub-steps to try (ms); the default sub-step is always added")
    parser.add_argument("--rk4-friction-stiffness-max", type=float, default=None,
                        help="what-if: RK4 up to this friction stiffness (module doc)")
    args = parser.parse_args()
    laws = args.laws.split(",")
    substeps_ms = sorted({float(ms) for ms in args.substeps_ms.split(",")}
                         | {DEFAULT_SUBSTEP_S * 1e3})
    if args.rk4_friction_stiffness_max is not None:
        plant_module.RK4_FRICTION_STIFFNESS_MAX = args.rk4_friction_stiffness_max
    spec = load_spec(args.scenario)
    timer = PlantTimer()
    print(f"reference: RK4 at {REFERENCE_SUBSTEP_S * 1e3:g} ms; budget {BUDGET_DEG:g} deg; "
          f"default sub-step {DEFAULT_SUBSTEP_S * 1e3:g} ms; RK4 up to friction stiffness "
          f"{plant_module.RK4_FRICTION_STIFFNESS_MAX:g}; cost: median of {args.repeats}")
    print(f"{'law':>9} | {'substep':>8} | {'to s':>5} | {'max |dq| deg':>12} | "
          f"{'plant us':>8} | {'x real time':>11} | budget")
    print(f"{'-' * 9}-|-{'-' * 8}-|-{'-' * 5}-|-{'-' * 12}-|-{'-' * 8}-|-{'-' * 11}-|-------")
    within: dict[float, bool] = dict.fromkeys(substeps_ms, True)
    plant_us: dict[float, list[float]] = {ms: [] for ms in substeps_ms}
    metrics: dict[tuple[str, float], dict] = {}
    compared: dict[str, int] = {}  # per law, the phases that end before the reference is lost
    for law in laws:
        reference = HeadlessRunner().run(spec.with_simulator(substep_s=REFERENCE_SUBSTEP_S), law)
        lost = np.flatnonzero(np.max(np.abs(reference.e_rad), axis=1)
                              > np.deg2rad(LOST_ERROR_DEG))
        span = int(lost[0]) if lost.size else len(reference.t_s)
        compared[law] = sum(p.t_end_s <= span / spec.rate_hz + 1e-9 for p in spec.phases)
        for ms in substeps_ms:
            walls, step_us, log = [], [], None
            for _ in range(args.repeats):
                timer.spent_s = 0.0
                started = time.perf_counter()
                log = HeadlessRunner().run(spec.with_simulator(substep_s=ms * 1e-3), law)
                walls.append(time.perf_counter() - started)
                step_us.append(1e6 * timer.spent_s / len(log.t_s))
            assert log is not None
            if len(log.q_rad) < span:
                dq_deg = float("inf")  # this run stopped before the reference lost the arm
            else:
                diff = log.q_rad[:span] - reference.q_rad[:span]
                dq_deg = float(np.rad2deg(np.max(np.abs(diff))))
            ok = dq_deg <= BUDGET_DEG
            within[ms] &= ok
            plant_us[ms].append(statistics.median(step_us))
            metrics[law, ms] = phase_metrics(log, spec)
            realtime = len(log.t_s) / spec.rate_hz / statistics.median(walls)
            print(f"{law:>9} | {ms:5.2f} ms | {span / spec.rate_hz:5.1f} | {dq_deg:12.6f} | "
                  f"{plant_us[ms][-1]:8.1f} | {realtime:11.1f} | {'ok' if ok else 'over'}")
    report_choice(laws, spec, within, plant_us, metrics, compared)


def report_choice(laws: list[str], spec: StudySpec, within: dict[float, bool],
                  plant_us: dict[float, list[float]], metrics: dict,
                  compared: dict[str, int]) -> None:
    """The cheapest sub-step within budget for every law, and the metrics it would move."""
    default_ms = DEFAULT_SUBSTEP_S * 1e3
    print(f"\nlargest move of any paper-study metric against the default {default_ms:g} ms "
          f"(worst joint, RMS and max per phase; budget {METRIC_BUDGET_DEG:g} deg; phases "
          + ", ".join(f"{law} p1-p{compared[law]}" for law in laws) + "):")
    for ms in within:
        moves = [largest_move(metrics[law, ms], metrics[law, default_ms], compared[law])
                 for law in laws]
        print(f"  {ms:5.2f} ms: " + ", ".join(f"{law} {m:.6f}" for law, m in
                                             zip(laws, moves, strict=True))
              + f"; plant {statistics.mean(plant_us[ms]):.0f} us per period (mean over laws)")
    ok = [ms for ms in within if within[ms]]
    if not ok:
        print("no sub-step meets the budget for every law")
        return
    best = min(ok, key=lambda ms: statistics.mean(plant_us[ms]))
    print(f"cheapest sub-step within budget for every law: {best:g} ms")
    if best == default_ms:
        return
    names = [p.name for p in spec.phases]
    print(f"\nmetrics at {default_ms:g} ms (before) and {best:g} ms (after), worst joint, deg:")
    print(f"{'law':>9} | {'phase':>26} | {'RMS before':>11} | {'RMS after':>11} | "
          f"{'max before':>11} | {'max after':>11}")
    for law in laws:
        before, after = metrics[law, default_ms], metrics[law, best]
        for i, name in enumerate(names):
            cells = [before["rms_error_deg"][i], after["rms_error_deg"][i],
                     before["max_abs_error_deg"][i], after["max_abs_error_deg"][i]]
            print(f"{law:>9} | {name:>26} | " + " | ".join(
                f"{'lost':>11}" if c is None else f"{c:11.6f}" for c in cells))


if __name__ == "__main__":
    main()
