"""Figures like the paper's Figs. 4-13, every controller on the same axes (PNG).

Only the report imports matplotlib (Agg backend): nodes never pay for it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np

from .metrics import PhaseSpan, RunSamples

COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple", "tab:orange", "tab:brown")
DPI = 110
#: Every figure this module writes is named like this (stale ones are found by it).
FIGURE_GLOB = "fig_*.png"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _grid(plt, run: RunSamples, title: str):
    n_arms = run.n_arms
    n = run.e_rad.shape[1] // n_arms
    fig, axes = plt.subplots(n, n_arms, figsize=(5.0 * n_arms, 2.1 * n + 0.8), sharex=True,
                             squeeze=False)
    fig.suptitle(title)
    return fig, axes, n


def _label(run: RunSamples, index: int, arm: int, joint: int) -> str:
    return run.joint_names[index] if run.joint_names else f"arm{arm + 1} joint{joint + 1}"


def _decorate(ax, phases: Sequence[PhaseSpan], runs: Mapping[str, RunSamples]) -> None:
    for p in phases[1:]:
        ax.axvline(p.t_start_s, color="0.6", lw=0.8, ls="--")
    for i, run in enumerate(runs.values()):
        if run.diverged_at_s is not None:
            ax.axvline(run.diverged_at_s, color=COLORS[i % len(COLORS)], lw=1.0, ls=":")
    if phases:
        ax.set_xlim(phases[0].t_start_s, phases[-1].t_end_s)
    ax.grid(True, lw=0.3)


def _per_joint_figure(
    runs: Mapping[str, RunSamples],
    phases: Sequence[PhaseSpan],
    path: Path,
    title: str,
    ylabel: str,
    series: Callable[[RunSamples], np.ndarray | None],
    reference: Callable[[RunSamples], np.ndarray | None] | None = None,
    symlog: bool = False,
    reference_label: str = "reference",
) -> Path | None:
    first = next(iter(runs.values()))
    if all(series(r) is None for r in runs.values()):
        return None
    plt = _pyplot()
    fig, axes, n = _grid(plt, first, title)
    for arm in range(first.n_arms):
        for j in range(n):
            ax = axes[j, arm]
            idx = arm * n + j
            if reference is not None and reference(first) is not None:
                ax.plot(first.t_s, reference(first)[:, idx], color="k", lw=1.0, ls="--",
                        label=reference_label)
            for c, (name, run) in enumerate(runs.items()):
                data = series(run)
                if data is not None and len(run.t_s):
                    ax.plot(run.t_s, data[:, idx], color=COLORS[c % len(COLORS)], lw=0.9,
                            label=name)
            if symlog:
                ax.set_yscale("symlog", linthresh=1.0)
            ax.set_title(_label(first, idx, arm, j), fontsize=9)
            ax.set_ylabel(ylabel, fontsize=8)
            _decorate(ax, phases, runs)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def write_figures(runs: Mapping[str, RunSamples], phases: Sequence[PhaseSpan],
                  out_dir: str | Path) -> list[Path]:
    """Write the study's figures into out_dir; returns the files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    def deg(a: np.ndarray | None) -> np.ndarray | None:
        return None if a is None else np.rad2deg(a)

    def eso_error(r: RunSamples) -> np.ndarray | None:
        if r.eso_disturbance is None or r.true_disturbance is None or not np.any(
                r.eso_disturbance):
            return None
        return r.eso_disturbance - r.true_disturbance

    specs = [
        ("fig_joint_outputs.png", "Joint outputs vs reference", "q (deg)",
         lambda r: deg(r.q_rad), lambda r: deg(r.q_d_rad), False),
        ("fig_tracking_errors.png", "Tracking errors e = q - q_d", "e (deg)",
         lambda r: deg(r.e_rad), None, False),
        ("fig_sync_errors.png", "Synchronisation errors e_s = (L x I) e", "e_s (deg)",
         lambda r: deg(r.e_s_rad), None, False),
        ("fig_nussbaum_gains.png", "Nussbaum gains N(zeta)", "N", lambda r: r.nussbaum_gain,
         None, True),
        ("fig_torques.png", "Commanded joint torques (after saturation)", "tau (N·m)",
         lambda r: r.torque_nm, None, False),
        ("fig_eso_errors.png", "ESO error: estimate - true lumped disturbance", "rad/s²",
         eso_error, None, False),
    ]
    written = []
    for name, title, ylabel, series, ref, symlog in specs:
        path = _per_joint_figure(runs, phases, out / name, title, ylabel, series, ref, symlog)
        if path is not None:
            written.append(path)
    with_eso = {k: r for k, r in runs.items() if eso_error(r) is not None}
    if with_eso:
        written += _disturbance_figures(with_eso, phases, out)
    # The folder shows one run: figures an earlier run left (its laws, its ESO) go.
    for stale in set(out.glob(FIGURE_GLOB)) - set(written):
        stale.unlink()
    return written


def _disturbance_figures(runs: Mapping[str, RunSamples], phases: Sequence[PhaseSpan],
                         out: Path) -> list[Path]:
    written = []
    for name, run in runs.items():
        path = _per_joint_figure(
            {f"{name} estimate": run}, phases, out / f"fig_disturbance_{name}.png",
            f"Lumped disturbance and its ESO estimate ({name})", "rad/s²",
            lambda r: r.eso_disturbance, lambda r: r.true_disturbance,
            reference_label="true lumped disturbance")
        if path is not None:
            written.append(path)
    return written
