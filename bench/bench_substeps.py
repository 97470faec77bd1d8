"""Plant sub-step by accuracy: max |dq| against a fine RK4 reference, and speed.

    .venv/bin/python bench/bench_substeps.py [--laws proposed,ssmc,ctc] [--repeats 3]

Runs the paper study closed loop (the law reacts to the plant it sees) once per
sub-step and compares the joint trajectory at every control sample with the same
study integrated at REFERENCE_SUBSTEP_S, until the reference loses the arm ("to s").
The budget (issue 13) is 0.001 deg; the plant's default sub-step
(dualarm_sim.plant.DEFAULT_SUBSTEP_S) should be the largest that meets it for every law.
Speed is the median real-time factor of `--repeats` runs.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from dualarm_sim.plant import DEFAULT_SUBSTEP_S
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.spec import load_spec

#: The reference integration: RK4 at 0.1 ms, ten times finer than the old default.
REFERENCE_SUBSTEP_S = 1e-4
#: Issue 13's accuracy budget on the joint trajectory (deg).
BUDGET_DEG = 1e-3
SUBSTEPS_MS = (1.0, 2.0, 2.5, 5.0, 10.0)
#: Once the reference's tracking error passes this (deg) the law has lost the arm (CTC
#: after a reversal): the motion from there is chaotic, its differences measure the
#: loop's sensitivity, not the integrator, so the comparison stops there.
LOST_ERROR_DEG = 20.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laws", default="proposed,ssmc,ctc")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scenario", default=None)
    args = parser.parse_args()
    spec = load_spec(args.scenario)
    print(f"reference: RK4 at {REFERENCE_SUBSTEP_S * 1e3:g} ms; budget {BUDGET_DEG:g} deg; "
          f"default sub-step {DEFAULT_SUBSTEP_S * 1e3:g} ms")
    print(f"{'law':>9} | {'substep':>8} | {'to s':>5} | {'max |dq| deg':>12} | "
          f"{'x real time':>11} | budget")
    print(f"{'-' * 9}-|-{'-' * 8}-|-{'-' * 5}-|-{'-' * 12}-|-{'-' * 11}-|-------")
    best: dict[str, float] = {}
    for law in args.laws.split(","):
        reference = HeadlessRunner(substep_s=REFERENCE_SUBSTEP_S).run(spec, law)
        sim_s = len(reference.t_s) / spec.rate_hz
        lost = np.flatnonzero(np.max(np.abs(reference.e_rad), axis=1)
                              > np.deg2rad(LOST_ERROR_DEG))
        span = int(lost[0]) if lost.size else len(reference.t_s)
        for ms in SUBSTEPS_MS:
            walls, log = [], None
            for _ in range(args.repeats):
                started = time.perf_counter()
                log = HeadlessRunner(substep_s=ms * 1e-3).run(spec, law)
                walls.append(time.perf_counter() - started)
            assert log is not None
            if len(log.q_rad) < span:
                dq_deg = float("inf")  # this run stopped before the reference lost the arm
            else:
                diff = log.q_rad[:span] - reference.q_rad[:span]
                dq_deg = float(np.rad2deg(np.max(np.abs(diff))))
            ok = dq_deg <= BUDGET_DEG
            if ok and best.get(law, 0.0) == ms_before(ms):
                best[law] = ms  # every finer sub-step met the budget too
            print(f"{law:>9} | {ms:5.1f} ms | {span / spec.rate_hz:5.1f} | {dq_deg:12.6f} | "
                  f"{sim_s / statistics.median(walls):11.1f} | {'ok' if ok else 'over'}")
    laws = args.laws.split(",")
    if all(law in best for law in laws):
        print(f"largest sub-step within budget for every law: "
              f"{min(best[law] for law in laws):g} ms")
    else:
        print("no sub-step meets the budget for every law")


def ms_before(ms: float) -> float:
    """The next finer sub-step of the table (0 before the first)."""
    i = SUBSTEPS_MS.index(ms)
    return SUBSTEPS_MS[i - 1] if i > 0 else 0.0


if __name__ == "__main__":
    main()
