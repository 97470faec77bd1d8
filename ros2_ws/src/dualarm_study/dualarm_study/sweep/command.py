"""`dualarm sweep` less its argument parsing: everything checked before the first run,
then the sweep into a folder, or one case into a scenario file."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

from dualarm_msgs_util.errors import ConfigError

from ..analysis.output_dir import prepare_output_dir
from .cases import draw_cases, write_case_scenario
from .config import load_sweep_config
from .engines import Progress, check_laws, run_sweep
from .outputs import sweep_json, sweep_meta, write_outputs


def sweep_to_folder(n_cases: int, seed: int, laws: Sequence[str], out_dir: str | os.PathLike[str],
                    config_file: str | os.PathLike[str] | None = None, jobs: int = 1,
                    cluster: str | None = None, mode: str = "robust",
                    progress: Progress | None = None, figures: bool = True) -> dict:
    """`dualarm sweep`: everything checked before the first run, then the sweep, then
    sweep.json, cases.csv, report.md and the figures in out_dir."""
    config = load_sweep_config(config_file)
    check_laws(laws)
    cases = draw_cases(n_cases, seed, config)
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    prepare_output_dir(out_dir)
    started = time.perf_counter()
    sweep = run_sweep(cases, laws, config, mode, jobs, cluster, progress)
    meta = sweep_meta(config, seed, n_cases, mode, jobs, cluster, time.perf_counter() - started)
    write_outputs(sweep, meta, out_dir, figures)
    return sweep_json(sweep, meta)


def case_to_file(index: int, n_cases: int, seed: int, path: str | os.PathLike[str],
                 config_file: str | os.PathLike[str] | None = None) -> Path:
    """`dualarm sweep --case K`: case K of the sweep of n_cases with this seed."""
    config = load_sweep_config(config_file)
    if not 0 <= index < n_cases:
        raise ConfigError(f"--case {index}", "", f"out of range (the sweep has cases 0 to "
                          f"{n_cases - 1}; --cases sets how many)")
    return write_case_scenario(draw_cases(n_cases, seed, config)[index], config, path, seed)
