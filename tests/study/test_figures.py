"""Figures are written and show data (pixels vary), not blank canvases."""

from __future__ import annotations

import matplotlib.image as mpimg
import numpy as np

from dualarm_study.analysis.figures import write_figures
from dualarm_study.analysis.metrics import PhaseSpan, RunSamples


def _run(t: np.ndarray, scale: float, with_eso: bool) -> RunSamples:
    e = scale * np.sin(np.outer(t, np.arange(1, 7)))
    return RunSamples(
        t_s=t, e_rad=e, e_s_rad=e - e[:, [3, 4, 5, 0, 1, 2]], torque_nm=10 * e, n_arms=2,
        nussbaum_gain=np.ones_like(e), eso_disturbance=e if with_eso else None,
        true_disturbance=1.1 * e if with_eso else None, q_rad=e, q_d_rad=0 * e,
        joint_names=tuple(f"arm{a}_joint{j}" for a in (1, 2) for j in (1, 2, 3)),
    )


def test_figures_are_written_and_not_blank(tmp_path):
    t = np.linspace(0.0, 4.0, 400)
    runs = {"proposed": _run(t, 0.01, True), "ssmc": _run(t, 0.05, False)}
    phases = [PhaseSpan("a", 0.0, 2.0, False), PhaseSpan("b", 2.0, 4.0, True)]
    written = write_figures(runs, phases, tmp_path)
    names = {p.name for p in written}
    assert {"fig_joint_outputs.png", "fig_tracking_errors.png", "fig_sync_errors.png",
            "fig_nussbaum_gains.png", "fig_torques.png", "fig_eso_errors.png",
            "fig_disturbance_proposed.png"} <= names
    for path in written:
        pixels = mpimg.imread(path)[..., :3]
        assert pixels.std() > 0.05, f"{path.name} looks blank"
        # Coloured curves, not only black axes on white.
        assert np.any(np.ptp(pixels, axis=-1) > 0.3), f"{path.name} has no coloured data"


def test_a_second_run_into_the_same_folder_leaves_no_figure_of_the_first(tmp_path):
    """A run without an ESO after one with it kept fig_eso_errors.png and the old law's
    disturbance figure, describing a run that is no longer there."""
    t = np.linspace(0.0, 4.0, 200)
    phases = [PhaseSpan("a", 0.0, 4.0, False)]
    first = write_figures({"proposed": _run(t, 0.01, True)}, phases, tmp_path)
    assert (tmp_path / "fig_disturbance_proposed.png") in first
    (tmp_path / "notes.txt").write_text("the user's own file")
    second = write_figures({"ssmc": _run(t, 0.05, False)}, phases, tmp_path)
    assert sorted(tmp_path.glob("fig_*.png")) == sorted(second)
    assert not (tmp_path / "fig_eso_errors.png").exists()
    assert (tmp_path / "notes.txt").exists()
