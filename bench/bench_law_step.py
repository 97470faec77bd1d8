"""The control law's cost alone: its compute over a recorded stream of measurements.

    .venv/bin/python bench/bench_law_step.py [--laws proposed,ssmc,ssmc_tde,ctc]
        [--repeats 5] [--sensors exact|noisy] [--baseline REF] [--periods N]

One headless paper-study run per law (working tree) records what the law was given
each period (measured q, dq and the reference) and the torque it answered. That stream
is then replayed into fresh laws, in a process of their own per tree (the working tree
and, with `--baseline REF`, git revision REF, alternating so both see the same load):
the same inputs give the same work, without the plant's cost or noise. Prints the
median us per period and whether each tree's torques equal the recorded ones bit for
bit (a check of a speed-up that must not move results). `--periods N` replays only
the first N periods (for `valgrind --tool=callgrind` instruction counts: run the
printed worker command with N and with 0 and take the difference).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_headless_study import REPO, export_tree, run_in_tree  # noqa: E402

#: The noisy sensor model of tests/controller/test_direction_pinned.py (every noise path
#: of the direction estimator runs under it).
NOISY_SENSORS = {"seed": 7, "default": {
    "encoder_counts_per_rev": 131072, "velocity": "difference",
    "measurement_delay_periods": 1, "actuation_delay_periods": 1,
    "position_noise_rad": 1e-4, "velocity_noise_rad_s": 5e-3}}
INPUTS = ("q", "dq", "q_d", "dq_d", "ddq_d")


def description_file(folder: Path, sensors: str) -> Path | None:
    """None for exact sensors, else config/dualarm.yaml with NOISY_SENSORS."""
    if sensors == "exact":
        return None
    data = yaml.safe_load((REPO / "config" / "dualarm.yaml").read_text())
    desc = data["/**"]["ros__parameters"]["description"]
    for arm in desc["arm_names"]:
        desc[arm]["urdf"] = str(REPO / desc[arm]["urdf"])
    desc["sensors"] = NOISY_SENSORS
    path = folder / "dualarm_noisy.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _spec(description: Path | None):
    from dualarm_study.spec import load_spec

    return load_spec(REPO / "config" / "study_paper.yaml", description,
                     REPO / "config" / "controller.yaml")


def record(law: str, description: Path | None, out: Path) -> int:
    """One closed-loop run of `law`; its inputs and torques saved to `out` (npz)."""
    from dualarm_controller.laws import make_law
    from dualarm_sim.plant import MultiArmPlant
    from dualarm_study.closed_loop import run_study

    spec = _spec(description)
    config = spec.law_config(law)
    control = make_law(law, spec.model, config.gains, config.dt_s)
    calls: list[tuple[np.ndarray, ...]] = []
    torques: list[np.ndarray] = []
    resets: list[tuple[np.ndarray, np.ndarray]] = []
    compute, reset = control.compute, control.reset

    def recorded_compute(*args: np.ndarray) -> np.ndarray:
        calls.append(tuple(np.array(a, dtype=float) for a in args))
        torques.append(np.array(compute(*args)))
        return torques[-1]

    def recorded_reset(q: np.ndarray, dq: np.ndarray) -> None:
        resets.append((np.array(q), np.array(dq)))
        reset(q, dq)

    control.compute, control.reset = recorded_compute, recorded_reset
    run_study(MultiArmPlant(spec.plant_model()), control, spec.timeline, config.rate_hz)
    stream = {name: np.array([c[i] for c in calls]) for i, name in enumerate(INPUTS)}
    np.savez(out, reset_q=resets[0][0], reset_dq=resets[0][1], torque=np.array(torques),
             **stream)
    return len(calls)


def replay(law: str, description: Path | None, stream_file: Path, repeats: int,
           periods: int | None) -> dict:
    """Median wall time per period of `law.compute` over the stream, and bit identity."""
    from dualarm_controller.laws import make_law

    spec = _spec(description)
    config = spec.law_config(law)
    with np.load(stream_file) as archive:
        data = dict(archive)
    n = len(data["q"]) if periods is None else min(periods, len(data["q"]))
    inputs = [tuple(data[name][k] for name in INPUTS) for k in range(n)]
    per_period_us, identical = [], True
    for _ in range(repeats):
        control = make_law(law, spec.model, config.gains, config.dt_s)
        control.reset(data["reset_q"], data["reset_dq"])
        out = np.empty((n, control.nv))
        started = time.perf_counter()
        for k, args in enumerate(inputs):
            out[k] = control.compute(*args)
        per_period_us.append(1e6 * (time.perf_counter() - started) / max(n, 1))
        identical &= bool(np.array_equal(out.view(np.uint64), data["torque"][:n].view(np.uint64)))
    return {"us": statistics.median(per_period_us), "identical": identical, "periods": n}


def run_worker(tree: Path, args: list[str]) -> dict:
    """`replay` in a fresh process that imports the packages of `tree`."""
    return run_in_tree(__file__, tree, args)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laws", default="proposed,ssmc,ssmc_tde,ctc")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3,
                        help="alternations of the trees (each: one worker of --repeats)")
    parser.add_argument("--sensors", choices=("exact", "noisy"), default="exact")
    parser.add_argument("--baseline", default=None, metavar="REF")
    parser.add_argument("--periods", type=int, default=None)
    parser.add_argument("--worker", nargs=3, default=None, help=argparse.SUPPRESS,
                        metavar=("LAW", "DESCRIPTION", "STREAM"))
    args = parser.parse_args()
    if args.worker:
        import dualarm_controller

        law, description, stream = args.worker
        result = replay(law, Path(description) if description != "-" else None, Path(stream),
                        args.repeats, args.periods)
        result["imported_from"] = dualarm_controller.__file__
        print(json.dumps(result))
        return

    laws = args.laws.split(",")
    with tempfile.TemporaryDirectory(prefix="bench_law_") as tmp:
        folder = Path(tmp)
        description = description_file(folder, args.sensors)
        trees = {"after": REPO}
        if args.baseline:
            (folder / "tree").mkdir()
            trees = {"before": export_tree(args.baseline, folder / "tree"), **trees}
        results: dict[tuple[str, str], list[dict]] = {}
        for law in laws:
            stream = folder / f"{law}.npz"
            periods = record(law, description, stream)
            worker_args = [law, str(description or "-"), str(stream),
                           "--repeats", str(args.repeats)]
            if args.periods is not None:
                worker_args += ["--periods", str(args.periods)]
            print(f"{law}: {periods} periods recorded; worker: cd TREE && "
                  f"{sys.executable} {__file__} --worker {' '.join(worker_args)}",
                  file=sys.stderr)
            for _ in range(args.rounds):
                for label, tree in trees.items():
                    results.setdefault((law, label), []).append(run_worker(tree, worker_args))
    print(f"law compute, us per 10 ms period (median of {args.rounds} x {args.repeats}); "
          f"sensors {args.sensors}"
          + (f"; before = {args.baseline}, after = working tree" if args.baseline else ""))
    print(f"{'law':>9} | {'tree':>6} | {'us':>7} | bit-identical")
    for law in laws:
        for label in trees:
            runs = results[(law, label)]
            us = statistics.median(r["us"] for r in runs)
            print(f"{law:>9} | {label:>6} | {us:7.1f} | {all(r['identical'] for r in runs)}")
        if args.baseline:
            before = statistics.median(r["us"] for r in results[(law, "before")])
            after = statistics.median(r["us"] for r in results[(law, "after")])
            print(f"{law:>9} | {'ratio':>6} | {before / after:6.2f}x |")


if __name__ == "__main__":
    main()
