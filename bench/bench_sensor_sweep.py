"""Sensor sweep (issue 14): the paper study headless at rising sensor noise, per law.

Every level uses the issue's sensor model - 17-bit encoders, velocity from differences,
one period of delay each way - plus position noise sigma_q (rad) and velocity noise
sigma_dq = 50 sigma_q (rad/s, the issue's ratio 1e-3 : 0.05). Per law and level it
records the worst-joint RMS error of each phase, the recovery after each direction
change and whether the arm was lost, then writes

    OUT/sensor_sweep.md    the table
    OUT/sensor_sweep.json  the numbers
    OUT/fig_sensor_sweep.png  RMS per phase and recovery against sigma_q, one line a law

    .venv/bin/python bench/bench_sensor_sweep.py [--levels 0,1e-4,3e-4,1e-3]
        [--laws proposed,ssmc,ssmc_tde] [--jobs 2] [--out runs/sensor-sweep]
        [--config config/controller.yaml]
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from multiprocessing import Pool
from pathlib import Path

import numpy as np
import yaml

from dualarm_study.analysis.metrics import worst
from dualarm_study.experiment import HeadlessRunner
from dualarm_study.runner import law_metrics
from dualarm_study.spec import load_spec

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "config"
#: The issue's sensor model, before noise.
ISSUE_MODEL = {"encoder_counts_per_rev": 131072, "velocity": "difference",
               "measurement_delay_periods": 1, "actuation_delay_periods": 1}
#: sigma_dq / sigma_q of every level (the issue's 0.05 rad/s at 1e-3 rad).
VELOCITY_PER_POSITION_NOISE = 50.0
SENSOR_SEED = 7


def description_with_noise(folder: Path, sigma_q_rad: float) -> Path:
    """config/dualarm.yaml with the issue's sensor model at this noise level."""
    data = yaml.safe_load((CONFIG / "dualarm.yaml").read_text())
    desc = data["/**"]["ros__parameters"]["description"]
    for arm in desc["arm_names"]:
        desc[arm]["urdf"] = str(REPO / desc[arm]["urdf"])
    desc["sensors"] = {"seed": SENSOR_SEED, "default": {
        **ISSUE_MODEL, "position_noise_rad": float(sigma_q_rad),
        "velocity_noise_rad_s": VELOCITY_PER_POSITION_NOISE * float(sigma_q_rad)}}
    path = folder / f"dualarm_sigma{sigma_q_rad:g}.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def run_one(job: tuple[str, float, str, str]) -> dict:
    law, sigma_q, folder, controller_file = job
    desc = description_with_noise(Path(folder), sigma_q)
    spec = load_spec(CONFIG / "study_paper.yaml", desc, controller_file)
    log = HeadlessRunner().run(spec, law)
    phases = law_metrics(log, spec)["phases"]
    return {
        "law": law, "sigma_q_rad": sigma_q, "lost_at_s": log.diverged_at_s,
        "rms_deg": [worst(p["rms_error_deg"]) for p in phases],
        "max_deg": [worst(p["max_abs_error_deg"]) for p in phases],
        "recovery_s": [p["recovery_s"] for p in phases if p.get("direction_change")],
        "switches": [p.get("direction_switches") for p in phases],
    }


def _cell(value: float | None, digits: int = 2) -> str:
    return "—" if value is None else f"{value:.{digits}f}"


def write_table(results: list[dict], path: Path) -> None:
    lines = ["# Sensor sweep: paper study, issue sensor model + noise",
             "",
             f"sigma_dq = {VELOCITY_PER_POSITION_NOISE:g} sigma_q; worst-joint RMS/max (deg) "
             "per phase, recovery (s) after the p3 and p4 reversals, direction switches "
             "per phase.",
             "",
             "| law | sigma_q (rad) | p1 | p2 | p3 | p4 | recovery p3, p4 | switches | lost |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        phases = [f"{_cell(a)}/{_cell(b, 1)}" if a is not None else "—"
                  for a, b in zip(r["rms_deg"], r["max_deg"], strict=True)]
        rec = ", ".join(_cell(v) for v in r["recovery_s"])
        lost = "—" if r["lost_at_s"] is None else f"{r['lost_at_s']:.2f} s"
        lines.append(f"| {r['law']} | {r['sigma_q_rad']:g} | " + " | ".join(phases)
                     + f" | {rec} | {r['switches']} | {lost} |")
    path.write_text("\n".join(lines) + "\n")


def write_figure(results: list[dict], laws: list[str], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 5, figsize=(17, 3.6), constrained_layout=True)
    for law in laws:
        rows = [r for r in results if r["law"] == law]
        sigma = np.array([max(r["sigma_q_rad"], 1e-5) for r in rows])
        for p in range(4):
            rms = [np.nan if r["rms_deg"][p] is None else r["rms_deg"][p] for r in rows]
            axes[p].plot(sigma, rms, marker="o", label=law)
        rec = [np.nan if not r["recovery_s"] or r["recovery_s"][0] is None
               else max(v if v is not None else np.nan for v in r["recovery_s"])
               for r in rows]
        never = bool(np.all(np.isnan(rec)))
        axes[4].plot(sigma, rec, marker="o",
                     label=f"{law} (never within the band)" if never else law)
    for p, ax in enumerate(axes[:4]):
        ax.set_title(f"p{p + 1}: worst-joint RMS")
        ax.set_ylabel("deg")
    axes[4].set_title("slowest recovery (p3, p4)")
    axes[4].set_ylabel("s")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("sigma_q (rad); 0 drawn at 1e-5")
        ax.grid(True, alpha=0.3)
    axes[0].legend()
    axes[4].legend(fontsize="small")
    fig.suptitle("Paper study under the issue's sensor model (17 bit, differenced velocity, "
                 "1 + 1 periods of delay) with rising noise")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", default="0,1e-4,3e-4,1e-3")
    parser.add_argument("--laws", default="proposed,ssmc,ssmc_tde")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default=str(REPO / "runs" / "sensor-sweep"))
    parser.add_argument("--config", default=str(CONFIG / "controller.yaml"))
    args = parser.parse_args()
    levels = [float(v) for v in args.levels.split(",")]
    laws = args.laws.split(",")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as folder, Pool(args.jobs) as pool:
        jobs = [(law, sigma, folder, args.config) for law in laws for sigma in levels]
        results = []
        for done, result in enumerate(pool.imap(run_one, jobs), start=1):
            results.append(result)
            print(f"  {done}/{len(jobs)}: {result['law']} sigma_q {result['sigma_q_rad']:g}"
                  f" -> lost {result['lost_at_s']}", flush=True)
    write_table(results, out / "sensor_sweep.md")
    (out / "sensor_sweep.json").write_text(json.dumps(results, indent=1))
    write_figure(results, laws, out / "fig_sensor_sweep.png")
    print((out / "sensor_sweep.md").read_text())
    print(f"{len(results)} runs in {time.perf_counter() - started:.0f} s -> {out}")


if __name__ == "__main__":
    main()
