"""Reference bound for direction-fault recovery: the proposed law told the true Pi late.

Measurement only. The oracle reads the simulated plant's Pi, which no real controller
(and none of the project's laws) may do; it shows what a perfect estimator that
decides `delay` control periods after the fault would reach. A fault shows in the
measurement one period after it starts (more under the description's sensor model:
its measurement delay, plus one for a differenced velocity), so delay 1 is the best
any estimator can do without sensors. Like the robust estimator on a change, the
oracle rolls x3 back to its value when the fault started and boosts the reaching rate
for `boost_time_s`. The cases are `dualarm sweep`'s, drawn from its config file (whose
description_file, e.g. one with a `sensors` block, plant and law both use).

    .venv/bin/python bench/bench_direction_oracle.py [--cases 100] [--seed 7]
        [--delays 1,2] [--config config/sweep.yaml]
"""

from __future__ import annotations

import argparse
from collections import deque
from multiprocessing import Pool

import numpy as np

from dualarm_controller.laws import ProposedLaw
from dualarm_description.model import build_model
from dualarm_sim.plant import MultiArmPlant
from dualarm_study.analysis.metrics import RECOVERY_BAND_DEG, longest_saturation_s
from dualarm_study.closed_loop import run_study
from dualarm_study.sweep.cases import SweepCase, case_timeline, draw_cases
from dualarm_study.sweep.config import SweepConfig, load_sweep_config
from dualarm_study.sweep.robots import robot_of
from dualarm_study.sweep.scoring import recovery_in_band


class PiOracleLaw(ProposedLaw):
    """The proposed law with tau = sat(tau0 / Pi), Pi read from the plant `delay`
    periods late; no estimator, no probe."""

    def __init__(self, plant: MultiArmPlant, delay: int, gains, dt_s: float) -> None:
        super().__init__(build_model(plant.arms.description), gains, dt_s)
        self.plant = plant
        self.delay = int(delay)
        self.boost_steps = int(round(gains.direction.boost_time_s / dt_s))
        self.rate = gains.direction.reaching_rate_s

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        super().reset(q, dq)
        self.pi_seen = deque([np.ones(self.nv)] * (self.delay + 1), maxlen=self.delay + 1)
        self.known = np.ones(self.nv)
        self.since = self.boost_steps
        self.x3_at_fault = self.eso.x_hat[2].copy()

    def compute(self, q, dq, q_d, dq_d, ddq_d):
        # The plant's Pi in force over the coming period (the loop applies the fault
        # of this instant before calling the law).
        self.pi_seen.append(self.plant.direction_gain.copy())
        if np.any(self.pi_seen[-1] != self.pi_seen[-2]):
            self.x3_at_fault = self.eso.x_hat[2].copy()
        self.since += 1
        if np.any(self.pi_seen[0] != self.known):
            self.known = self.pi_seen[0].copy()
            self.since = 0
            self.eso.x_hat[2] = self.x3_at_fault
        return super().compute(q, dq, q_d, dq_d, ddq_d)

    def observe(self, q, dq, m, nle) -> None:
        return

    def direction_gain(self):
        return 1.0 / self.known

    def modelled_drive(self, tau):
        return self.known * tau

    def drive_gain(self):
        return self.known

    def excitation(self, s):
        return np.zeros(self.nv)

    def adapt(self, s, tau0) -> None:
        return

    def reaching_gain(self, m):
        boost = self.rate if self.since < self.boost_steps else 0.0
        return np.maximum(self.gains.k, boost * np.diag(m))


def evaluate(args: tuple[SweepCase, int, SweepConfig]) -> dict:
    """Peak, recovery and saturation of one case under the oracle (bands as the sweep's,
    without the fault-free reference run: 1 deg, so large forces may read as misses)."""
    case, delay, config = args
    robot = robot_of(config)
    cfg = robot.controller("proposed", "robust")
    plant = MultiArmPlant(build_model(robot.description, plant=True))
    law = PiOracleLaw(plant, delay, cfg.gains, cfg.dt_s)
    log = run_study(plant, law, case_timeline(case, config), cfg.rate_hz)
    t, e = log.t_s, np.rad2deg(log.e_rad)
    events = []
    for onset, end in case.event_windows(config.duration_s):
        window = (t >= onset) & (t < end)
        events.append({"peak_deg": float(np.max(np.abs(e[window]))) if window.any() else None,
                       "recovery_s": recovery_in_band(t, e, onset, end, RECOVERY_BAND_DEG)})
    return {"case": case, "delay": delay, "events": events, "lost": log.diverged_at_s,
            "saturation_max_s": longest_saturation_s(t, log.torque_nm, robot.effort_limit_nm)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--delays", default="1,2", help="comma-separated periods")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--config", help="sweep config (default config/sweep.yaml)")
    args = parser.parse_args()
    config = load_sweep_config(args.config)
    goals = config.goals
    cases = [c for c in draw_cases(args.cases, args.seed, config) if c.has_direction_faults]
    print(f"{len(cases)} direction-fault cases of {args.cases}, seed {args.seed}: "
          "oracle told Pi k periods late")
    print(f"| delay (periods) | peak < {goals.peak_deg:g} deg | saturation <= "
          f"{goals.saturation_s:g} s | recovered <= {goals.recovery_s:g} s (1 deg) "
          "| worst peak (deg) | lost |")
    print("|---|---|---|---|---|---|")
    for delay in (int(d) for d in args.delays.split(",")):
        with Pool(args.jobs) as pool:
            results = pool.map(evaluate, [(c, delay, config) for c in cases])
        peaks = [ev["peak_deg"] for r in results for ev in r["events"]
                 if ev["peak_deg"] is not None]
        peak_ok = sum(all(ev["peak_deg"] is not None and ev["peak_deg"] < goals.peak_deg
                          for ev in r["events"]) for r in results)
        sat_ok = sum(r["saturation_max_s"] <= goals.saturation_s for r in results)
        rec_ok = sum(all(ev["recovery_s"] is not None and ev["recovery_s"] <= goals.recovery_s
                         for ev in r["events"]) for r in results)
        lost = sum(r["lost"] is not None for r in results)
        print(f"| {delay} | {peak_ok} | {sat_ok} | {rec_ok} | {max(peaks):.1f} | {lost} |")


if __name__ == "__main__":
    main()
