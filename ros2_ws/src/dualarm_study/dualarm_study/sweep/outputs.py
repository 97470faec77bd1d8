"""A sweep's files: sweep.json, cases.csv, report.md and the figures."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import platform
import time
from collections.abc import Mapping
from operator import attrgetter
from pathlib import Path
from typing import Any

import numpy as np

from .cases import SweepCase
from .config import SweepConfig
from .scoring import longest_saturation, summary

#: Figures this module writes (a rerun into the same folder replaces them).
FIGURES = ("recovery_time.png", "peak_error.png", "peak_vs_force.png", "peak_vs_mass.png")
FIGURE_DPI = 110


def _fmt(x: float | None, digits: int) -> str:
    return "never" if x is None else f"{x:.{digits}f}"


def case_rows(sweep: dict[str, dict]) -> list[dict]:
    """cases.csv: one row per case and law."""
    rows = []
    for law, entry in sweep.items():
        for r in entry["results"]:
            c: SweepCase = r["case"]
            w = c.tool_force
            row = {
                "case": c.index, "law": law, "mode": r["mode"], "kind": c.kind,
                "first_fault_s": round(c.first_fault_s, 6),
                "second_fault_s": round(c.second_fault_s, 6),
                "first_joints": _joints(c.first_direction_gains),
                "second_joints": _joints(c.second_direction_gains),
                "mass_scales": ("" if not c.mass_scales
                                else ";".join(f"{m:.6g}" for m in c.mass_scales)),
                "mass_error": c.mass_error,
                "force_n": c.force_magnitude_n,
                "force_arm": "" if not w else w.arm_index + 1,
                "force_onset_s": "" if not w else round(w.onset_s, 6),
                "diverged_at_s": "" if r["diverged_at_s"] is None else r["diverged_at_s"],
                "false_switches": r["false_switches"],
                "saturation_max_s": r["saturation_max_s"],
            }
            for n, ev in enumerate(r["events"], start=1):
                row[f"recovery{n}_s"] = "" if ev["recovery_s"] is None else ev["recovery_s"]
                row[f"peak{n}_deg"] = "" if ev["peak_deg"] is None else ev["peak_deg"]
                row[f"band{n}_deg"] = ev.get("band_deg", "")
            row["passed"] = bool(r["passed"])
            row["wall_time_s"] = round(r["wall_time_s"], 4)
            rows.append(row)
    return rows


def _joints(gains: Mapping[str, float]) -> str:
    return ";".join(f"{j}={g:g}" for j, g in gains.items())


def sweep_json(sweep: dict[str, dict], meta: dict) -> dict:
    out: dict[str, Any] = {law: summary(entry["results"], entry["wall_time_s"])
                           for law, entry in sweep.items()}
    out["meta"] = meta
    return out


def markdown(sweep: dict[str, dict], meta: dict) -> str:
    g = meta["goals"]
    lines = [
        "# Direction-fault sweep",
        "",
        f"{meta['cases']} cases (seed {meta['seed']}, {meta['duration_s']:g} s each, "
        f"direction mode {meta['mode']}), drawn with `{meta['config']}`.",
        "",
        f"A case passes when nothing diverged, no healthy joint switched direction, no "
        f"joint stayed at its effort limit longer than {g['saturation_s']:g} s, and after "
        f"each fault event every |e| was back in the band within {g['recovery_s']:g} s "
        f"with a peak below {g['peak_deg']:g} deg.",
        "",
        "| law | cases | passed | diverged | false switches | worst recovery (s) "
        "| worst peak (deg) | longest saturation (s) | wall (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for law, entry in sweep.items():
        s = summary(entry["results"], entry["wall_time_s"])
        lines.append(f"| {law} | {s['cases']} | {s['passed']} | {s['diverged']} | "
                     f"{s['false_switches']} | {_fmt(s['worst_recovery_s'], 2)} | "
                     f"{_fmt(s['worst_peak_deg'], 2)} | "
                     f"{longest_saturation(entry['results']):.2f} | "
                     f"{s['wall_time_s']:.1f} |")
    lines += ["", "Figures: " + ", ".join(f"`{f}`" for f in FIGURES) + ".", ""]
    for law, entry in sweep.items():
        failed = [r for r in entry["results"] if not r["passed"]]
        lines.append(f"## {law}: {len(failed)} failed")
        lines.append("")
        if failed:
            lines += ["| case | kind | first | second | mass | force (N) | recovery (s) "
                      "| peak (deg) | diverged at (s) | false switches |",
                      "|---|---|---|---|---|---|---|---|---|---|"]
        for r in failed:
            c: SweepCase = r["case"]
            rec = " / ".join(_fmt(ev["recovery_s"], 2) for ev in r["events"])
            peak = " / ".join(_fmt(ev["peak_deg"], 2) for ev in r["events"])
            mass = "" if not c.mass_scales else " / ".join(f"x{m:.2f}" for m in c.mass_scales)
            lines.append(f"| {c.index} | {c.kind} | {_joints(c.first_direction_gains)} | "
                         f"{_joints(c.second_direction_gains)} | {mass} | "
                         f"{c.force_magnitude_n:.1f} | {rec} | {peak} | "
                         f"{_fmt(r['diverged_at_s'], 2)} | {r['false_switches']} |")
        if failed:
            lines += ["", f"Rerun one: `dualarm sweep --seed {meta['seed']} --case K --out "
                          "case.yaml`, then `dualarm study --headless --scenario case.yaml "
                          f"--controllers {law}`."]
        lines.append("")
    return "\n".join(lines)


def _finish_figure(fig, ax, xlabel: str, ylabel: str, path: Path) -> Path:
    """Label, lay out, save and close a figure of the sweep; the path written."""
    import matplotlib.pyplot as plt

    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=FIGURE_DPI)
    plt.close(fig)
    return path


def write_figures(sweep: dict[str, dict], out_dir: Path) -> list[Path]:
    """Recovery-time and peak-error distributions per law; peak error against the
    tool force and against the mass error."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    laws = list(sweep)

    def events(law: str, key: str) -> list[float]:
        return [ev[key] for r in sweep[law]["results"] for ev in r["events"]
                if ev[key] is not None]

    for name, key, label in (("recovery_time.png", "recovery_s", "recovery time (s)"),
                             ("peak_error.png", "peak_deg", "peak |e| (deg)")):
        fig, ax = plt.subplots(figsize=(6.4, 3.8))
        data = [events(law, key) for law in laws]
        finite = [x for d in data for x in d]
        bins = np.linspace(0.0, max(finite) if finite else 1.0, 30)
        for law, d in zip(laws, data, strict=True):
            missing = sum(ev[key] is None for r in sweep[law]["results"] for ev in r["events"])
            extra = f", {missing} never" if missing else ""
            ax.hist(d, bins=bins, alpha=0.6, label=f"{law} ({len(d)} events{extra})")
        paths.append(_finish_figure(fig, ax, label, "fault events", out_dir / name))

    for name, x_of, label in (("peak_vs_force.png", attrgetter("force_magnitude_n"),
                               "tool force (N)"),
                              ("peak_vs_mass.png", attrgetter("mass_error"),
                               "mass error |scale - 1|")):
        fig, ax = plt.subplots(figsize=(6.4, 3.8))
        for law in laws:
            xs, ys = [], []
            for r in sweep[law]["results"]:
                peaks = [ev["peak_deg"] for ev in r["events"] if ev["peak_deg"] is not None]
                if peaks:
                    xs.append(x_of(r["case"]))
                    ys.append(max(peaks))
            ax.scatter(xs, ys, s=12, alpha=0.7, label=law)
        paths.append(_finish_figure(fig, ax, label, "worst peak |e| of the case (deg)",
                                    out_dir / name))
    return paths


def sweep_meta(config: SweepConfig, seed: int, n_cases: int, mode: str, jobs: int,
               cluster: str | None, wall_s: float) -> dict:
    return {
        "seed": seed, "cases": n_cases, "config": config.source,
        "duration_s": config.duration_s, "mode": mode, "jobs": jobs, "cluster": cluster,
        "goals": dataclasses.asdict(config.goals), "wall_time_s": wall_s,
        "versions": {"python": platform.python_version(), "numpy": np.__version__},
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def write_outputs(sweep: dict[str, dict], meta: dict, out_dir: str | os.PathLike[str],
                  figures: bool = True) -> Path:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sweep.json").write_text(json.dumps(sweep_json(sweep, meta), indent=2,
                                               allow_nan=False) + "\n")
    rows = case_rows(sweep)
    with (out / "cases.csv").open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / "report.md").write_text(markdown(sweep, meta))
    if figures:
        write_figures(sweep, out)
    return out

