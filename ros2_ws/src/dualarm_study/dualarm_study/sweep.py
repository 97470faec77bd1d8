"""Randomised direction-fault sweeps: draw cases, run each headless, score, report.

A case (plain data, so it pickles to worker processes and cluster workers and prints
in a report) is a run of the paper's reference with friction, optionally plant mass
errors and a tool force, then two direction events at t1 and t2 (config/sweep.yaml
says what is drawn). Per event it scores recovery (every |e| inside the band for the
hold time; the band is 1 deg, or the case's own fault-free run's worst error plus a
margin when a large force keeps even that out of 1 deg), peak |e|, the longest
saturation, and false switches (sign changes on joints whose actuator was never
reversed).

Cases are drawn up front from one seed and every run is deterministic, so a sweep
gives the same results with any number of processes, or on a cluster.
`dualarm sweep` (cli.py) and bench/bench_direction_sweep.py call this module; it
depends on the plant, the laws and the metrics only, so it can move into a studies
package as it is.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import multiprocessing
import os
import platform
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dualarm_controller.gains import ControllerConfig
from dualarm_controller.laws import LAWS
from dualarm_description.model import Description
from dualarm_msgs_util.config import (
    DEFAULT_CONTROLLER_FILE,
    DEFAULT_DESCRIPTION_FILE,
    WILDCARD_NODE,
    ConfigError,
    Fields,
    node_parameters,
    parameter_file_text,
    resolve_path,
)
from dualarm_sim.scenario import (
    MAX_MASS_SCALE,
    MAX_TOOL_FORCE_N,
    MIN_MASS_SCALE,
    SCENARIO_TREE,
    Timeline,
    timeline_from_parameters,
)

from .analysis.metrics import (
    RECOVERY_BAND_DEG,
    RECOVERY_HOLD_S,
    RunSamples,
    direction_switches,
    longest_saturation_s,
)
from .analysis.output_dir import prepare_output_dir
from .experiment import HeadlessRunner
from .spec import StudySpec, load_spec

DEFAULT_CONFIG = "config/sweep.yaml"
#: The parameter file's node name.
NODE_NAME = "sweep"
KINDS = ("restore", "swap", "cumulative", "none")
DIRECTION_MODES = ("robust", "paper")
#: Matches the end of a sample window despite float sums of period stamps.
TIME_EPS_S = 1e-12
#: The hold time is met when the run inside the band is this close to it.
HOLD_EPS_S = 1e-9
#: Figures this module writes (a rerun into the same folder replaces them).
FIGURES = ("recovery_time.png", "peak_error.png", "peak_vs_force.png", "peak_vs_mass.png")
FIGURE_DPI = 110
#: The keys of each law's entry in sweep.json: a contract other tools read.
SUMMARY_KEYS = ("cases", "passed", "diverged", "false_switches", "worst_recovery_s",
                "worst_peak_deg", "wall_time_s")


# ----------------------------------------------------------------------------- config


@dataclass(frozen=True)
class Goals:
    recovery_s: float
    peak_deg: float
    saturation_s: float
    band_margin_deg: float


@dataclass(frozen=True)
class SweepConfig:
    """What a case draws and how it is scored (config/sweep.yaml)."""

    duration_s: float
    description_file: str
    controller_file: str
    reference: dict
    friction: dict
    kind_choices: tuple[str, ...]
    joint_count_choices: tuple[int, ...]
    fault_gain_choices: tuple[float, ...]
    first_fault_s: tuple[float, float]
    second_fault_after_s: tuple[float, float]
    mass_probability: float
    mass_scale: tuple[float, float]
    force_probability: float
    force_magnitude_n: tuple[float, float]
    force_onset_s: tuple[float, float]
    goals: Goals
    source: str = DEFAULT_CONFIG


@functools.lru_cache(maxsize=8)
def load_sweep_config(path: str | os.PathLike[str] | None = None) -> SweepConfig:
    """Read and check a sweep file; an error names the file and the field."""
    resolved = resolve_path(path or DEFAULT_CONFIG)
    return sweep_config_from_parameters(node_parameters(resolved, NODE_NAME), str(resolved))


def sweep_config_from_parameters(params: dict[str, Any], source: str) -> SweepConfig:
    f = Fields(params, source)
    duration = f.number("duration_s", strictly_positive=True)
    kinds = tuple(f.strings("kind_choices"))
    for i, kind in enumerate(kinds):
        if kind not in KINDS:
            raise ConfigError(source, f"kind_choices[{i}]",
                              f"unknown kind '{kind}' (known: {', '.join(KINDS)})")
    if not kinds:
        raise f.error("kind_choices", "give at least one kind")
    counts = _choices(f, "joint_count_choices", low=1.0)
    for i, c in enumerate(counts):
        if c != int(c):
            raise ConfigError(source, f"joint_count_choices[{i}]",
                              f"expected a whole number of joints, got {c:g}")
    gains = _choices(f, "fault_gain_choices", low=-1.0, high=1.0)
    for i, g in enumerate(gains):
        if g == 0.0:
            raise ConfigError(source, f"fault_gain_choices[{i}]",
                              "a zero gain leaves the joint uncontrollable")
    first = _range(f, "first_fault_s", low=0.0)
    if first[0] <= 0.0:
        raise f.error("first_fault_s", "the first fault must come after t = 0")
    after = _range(f, "second_fault_after_s", low=0.0)
    if after[0] <= 0.0:
        raise f.error("second_fault_after_s", "the second fault must come after the first")
    if first[1] + after[1] >= duration:
        raise f.error("second_fault_after_s",
                      f"first_fault_s[1] + second_fault_after_s[1] = {first[1] + after[1]:g} s"
                      f" must end before duration_s ({duration:g} s)")
    mass, force, goals = f.sub("mass", required=True), f.sub("force", required=True), \
        f.sub("goals", required=True)
    onset = _range(force, "onset_s", low=0.0)
    if onset[1] > first[0]:
        raise force.error("onset_s", f"the force must be on before the first fault "
                                     f"(first_fault_s[0] = {first[0]:g} s)")
    friction = f.sub("friction", required=True).data
    return SweepConfig(
        duration_s=duration,
        description_file=f.string("description_file", DEFAULT_DESCRIPTION_FILE),
        controller_file=f.string("controller_file", DEFAULT_CONTROLLER_FILE),
        reference=dict(f.sub("reference", required=True).data),
        friction=dict(friction),
        kind_choices=kinds,
        joint_count_choices=tuple(int(c) for c in counts),
        fault_gain_choices=tuple(gains),
        first_fault_s=first,
        second_fault_after_s=after,
        mass_probability=mass.number("probability", low=0.0, high=1.0),
        mass_scale=_range(mass, "scale", low=MIN_MASS_SCALE, high=MAX_MASS_SCALE),
        force_probability=force.number("probability", low=0.0, high=1.0),
        force_magnitude_n=_range(force, "magnitude_n", low=0.0, high=MAX_TOOL_FORCE_N),
        force_onset_s=onset,
        goals=Goals(
            recovery_s=goals.number("recovery_s", strictly_positive=True),
            peak_deg=goals.number("peak_deg", strictly_positive=True),
            saturation_s=goals.number("saturation_s", low=0.0),
            band_margin_deg=goals.number("band_margin_deg", low=0.0),
        ),
        source=source,
    )


def _choices(f: Fields, key: str, low: float, high: float | None = None) -> list[float]:
    values = f.numbers(key, low=low)
    if not values:
        raise f.error(key, "give at least one value")
    if high is not None:
        for i, v in enumerate(values):
            if v > high:
                raise ConfigError(f.source, f"{f.field(key)}[{i}]", f"must be <= {high:g}, "
                                                                    f"got {v:g}")
    return values


def _range(f: Fields, key: str, low: float, high: float | None = None) -> tuple[float, float]:
    lo, hi = f.numbers(key, length=2, low=low)
    if hi < lo:
        raise f.error(key, f"expected [low, high] with low <= high, got [{lo:g}, {hi:g}]")
    if high is not None and hi > high:
        raise f.error(key, f"must be <= {high:g}, got {hi:g}")
    return lo, hi


# ------------------------------------------------------------------------ the robot


@dataclass
class _Robot:
    """What every run of one worker process shares: the StudySpec of the sweep's
    description and controller files (read, checked and built once), and one more per
    other direction mode asked for."""

    spec: StudySpec
    others: dict[str, StudySpec] = field(default_factory=dict)

    @property
    def description(self) -> Description:
        return self.spec.description

    @property
    def joint_names(self) -> list[str]:
        return list(self.spec.model.joint_names)

    @property
    def arm_names(self) -> list[str]:
        return list(self.spec.description.arm_names)

    @property
    def effort_limit_nm(self) -> np.ndarray:
        return self.spec.model.effort_limit_nm

    def spec_for(self, mode: str) -> StudySpec:
        """The spec with direction mode `mode`."""
        if mode == self.spec.controller.gains.direction.mode:
            return self.spec
        if mode not in self.others:
            self.others[mode] = load_spec(description=self.spec.description_file,
                                          controller=self.spec.controller_file,
                                          direction_mode=mode)
        return self.others[mode]

    def controller(self, law: str, mode: str) -> ControllerConfig:
        return self.spec_for(mode).law_config(law)


@functools.lru_cache(maxsize=4)
def _robot(description_file: str, controller_file: str) -> _Robot:
    return _Robot(load_spec(description=description_file, controller=controller_file))


def robot_of(config: SweepConfig) -> _Robot:
    return _robot(config.description_file, config.controller_file)


# ------------------------------------------------------------------------ the cases


def make_case(rng: np.random.Generator, index: int, config: SweepConfig) -> dict:
    """One random case. The order of the draws is part of the seed's meaning: changing
    it changes every sweep that was ever reported for a seed."""
    robot = robot_of(config)
    joints = robot.joint_names
    n_arms = len(robot.arm_names)
    mass = ([float(rng.uniform(*config.mass_scale)) for _ in range(n_arms)]
            if rng.random() < config.mass_probability else None)
    wrench = None
    if rng.random() < config.force_probability:
        v = rng.normal(size=3)
        v = v / np.linalg.norm(v) * rng.uniform(*config.force_magnitude_n)
        wrench = {"arm": int(rng.integers(n_arms)), "force_n": v.tolist(),
                  "t_s": float(rng.uniform(*config.force_onset_s))}
    t1 = float(rng.uniform(*config.first_fault_s))
    t2 = t1 + float(rng.uniform(*config.second_fault_after_s))

    def pick() -> dict[str, float]:
        k = min(int(rng.choice(config.joint_count_choices)), len(joints))
        chosen = rng.choice(len(joints), size=k, replace=False)
        return {joints[j]: float(rng.choice(config.fault_gain_choices)) for j in chosen}

    kind = str(rng.choice(config.kind_choices))
    s1 = {} if kind == "none" else pick()
    s2 = {} if kind in ("restore", "none") else pick()
    if kind == "cumulative":
        s2 = s1 | s2
    return {"id": index, "kind": kind, "mass": mass, "wrench": wrench,
            "t1": t1, "t2": t2, "s1": s1, "s2": s2}


def draw_cases(n: int, seed: int, config: SweepConfig) -> list[dict]:
    if n < 1:
        raise ValueError(f"--cases must be at least 1, got {n}")
    rng = np.random.default_rng(seed)
    return [make_case(rng, i, config) for i in range(n)]


def case_parameters(case: dict, config: SweepConfig, with_direction: bool = True) -> dict:
    """The case as the scenario node's parameters (what `--case K` writes to a file)."""
    arm_names = robot_of(config).arm_names
    wrench = case["wrench"]
    events = {0.0: "start", case["t1"]: "fault1", case["t2"]: "fault2"}
    if wrench:
        events[wrench["t_s"]] = events.get(wrench["t_s"], "force")
    times = sorted(events) + [config.duration_s]
    phases: dict[str, dict] = {}
    for k in range(len(times) - 1):
        t = times[k]
        ph: dict = {"t_start_s": t, "t_end_s": times[k + 1]}
        if case["mass"]:
            ph["mass_scale"] = dict(zip(arm_names, case["mass"], strict=True))
        if wrench and t >= wrench["t_s"]:
            ph["wrench"] = {arm_names[wrench["arm"]]: {"force_n": list(wrench["force_n"])}}
        if with_direction:
            if t >= case["t2"]:
                ph["direction"] = dict(case["s2"])
            elif t >= case["t1"]:
                ph["direction"] = dict(case["s1"])
        phases[f"p{k}_{events[t]}"] = ph
    return {"duration_s": config.duration_s, "reference": config.reference,
            "defaults": {"friction": {"default": config.friction}}, "phases": phases}


def case_timeline(case: dict, config: SweepConfig, with_direction: bool = True) -> Timeline:
    robot = robot_of(config)
    return timeline_from_parameters(case_parameters(case, config, with_direction),
                                    f"<case {case['id']}>", robot.joint_names,
                                    robot.arm_names)


def write_case_scenario(case: dict, config: SweepConfig, path: str | os.PathLike[str],
                        seed: int | None = None) -> Path:
    """Case K as a scenario file `dualarm study --scenario FILE` reruns."""
    out = Path(path)
    header = [f"# dualarm sweep case {case['id']}" + (f" (seed {seed})" if seed is not None
                                                      else "") + f", kind {case['kind']}",
              f"# drawn with {config.source}; rerun: dualarm study --scenario {out}",
              f"# first fault at {case['t1']:.3f} s: {case['s1'] or 'none'}",
              f"# second fault at {case['t2']:.3f} s: {case['s2'] or 'none'}"]
    # Under `/**`, as config/study_paper.yaml: nodes started with the file get the timeline.
    body = parameter_file_text({WILDCARD_NODE: {SCENARIO_TREE: case_parameters(case, config)}},
                               out)
    try:
        if out.parent != Path(""):
            out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text("\n".join(header) + "\n" + body)
    except OSError as exc:
        raise ConfigError(out, "", f"cannot write the scenario file ({exc.strerror or exc})"
                          ) from None
    return out


# ----------------------------------------------------------------- running and scoring


def run_timeline(timeline: Timeline, config: SweepConfig, law: str, mode: str) -> RunSamples:
    """One headless run with the sweep's files, direction mode overridden (each run's
    plant gets a model of its own: its mass faults change the inertias)."""
    return HeadlessRunner().run(robot_of(config).spec_for(mode).with_timeline(timeline), law)


def recovery_in_band(t_s: np.ndarray, e_deg: np.ndarray, onset_s: float, end_s: float,
                     band_deg: float) -> float | None:
    """Time from onset until every |e| stays below band_deg for the hold time."""
    idx = np.flatnonzero((t_s >= onset_s - TIME_EPS_S) & (t_s < end_s - TIME_EPS_S))
    if idx.size == 0:
        return None
    dt = float(t_s[1] - t_s[0])
    inside = np.all(np.abs(e_deg[idx]) < band_deg, axis=1)
    start = None
    for i, ok in zip(idx, inside, strict=True):
        if not ok:
            start = None
            continue
        start = i if start is None else start
        if t_s[i] - t_s[start] + dt >= RECOVERY_HOLD_S - HOLD_EPS_S:
            return float(t_s[start] - onset_s)
    return None


def evaluate(case: dict, law: str = "proposed", mode: str = "robust",
             config: SweepConfig | None = None) -> dict:
    """Run one case with one law; per event recovery (s) and peak (deg), the longest
    saturation and false switches."""
    config = config or load_sweep_config()
    started = time.perf_counter()
    run = run_timeline(case_timeline(case, config), config, law, mode)
    ref = None
    if case["wrench"] or case["mass"]:
        # A case without direction faults is its own fault-free run.
        ref = run if not (case["s1"] or case["s2"]) else run_timeline(
            case_timeline(case, config, with_direction=False), config, law, mode)
    t, e = run.t_s, np.rad2deg(run.e_rad)
    events = []
    for onset, end in ((case["t1"], case["t2"]), (case["t2"], config.duration_s)):
        changed = case["kind"] != "none"
        if run.diverged_at_s is not None and run.diverged_at_s < end:
            events.append({"recovery_s": None, "peak_deg": None, "changed": changed})
            continue
        window = (t >= onset) & (t < end)
        band = RECOVERY_BAND_DEG
        if ref is not None:
            ref_window = (ref.t_s >= onset) & (ref.t_s < end)
            band = max(band, float(np.max(np.abs(np.rad2deg(ref.e_rad[ref_window]))))
                       + config.goals.band_margin_deg)
        events.append({"recovery_s": recovery_in_band(t, e, onset, end, band),
                       "peak_deg": float(np.max(np.abs(e[window]))), "band_deg": band,
                       "changed": changed})
    gain = run.nussbaum_gain
    never_reversed = np.all(run.direction_gain > 0.0, axis=0)
    result = {
        "case": case, "mode": mode, "law": law, "events": events,
        "diverged_at_s": run.diverged_at_s,
        "saturation_max_s": longest_saturation_s(t, run.torque_nm, robot_of(config)
                                                 .effort_limit_nm),
        "false_switches": 0 if gain is None else direction_switches(gain[:, never_reversed]),
        "wall_time_s": time.perf_counter() - started,
    }
    result["passed"] = passes(result, config.goals)
    return result


def passes(result: dict, goals: Goals | None = None) -> bool:
    """The goals of issue 5 for one case."""
    goals = goals or load_sweep_config().goals
    if result["diverged_at_s"] is not None or result["false_switches"]:
        return False
    if result["saturation_max_s"] > goals.saturation_s:
        return False
    return all(ev["recovery_s"] is not None and ev["recovery_s"] <= goals.recovery_s
               and ev["peak_deg"] < goals.peak_deg for ev in result["events"])


def summary(results: Sequence[dict], wall_time_s: float | None = None) -> dict:
    """The sweep.json entry of one law (JSON has no infinity: a worst value that was
    never reached, as when a case never recovered or diverged, is null)."""
    rec = [ev["recovery_s"] for r in results for ev in r["events"]]
    peak = [ev["peak_deg"] for r in results for ev in r["events"]]

    def worst(values: list[float | None]) -> float | None:
        return None if not values or any(v is None for v in values) else max(values)

    return {
        "cases": len(results),
        "passed": sum(bool(r["passed"]) for r in results),
        "diverged": sum(r["diverged_at_s"] is not None for r in results),
        "false_switches": sum(r["false_switches"] for r in results),
        "worst_recovery_s": worst(rec),
        "worst_peak_deg": worst(peak),
        "wall_time_s": (sum(r["wall_time_s"] for r in results) if wall_time_s is None
                        else wall_time_s),
    }


def longest_saturation(results: Sequence[dict]) -> float:
    return max((r["saturation_max_s"] for r in results), default=0.0)


# --------------------------------------------------------------------------- engines


def run_task(task: tuple[dict, str, str, SweepConfig]) -> dict:
    """One (case, law, mode) in whatever process runs it: pool worker or cluster worker."""
    case, law, mode, config = task
    return evaluate(case, law, mode, config)


Progress = Callable[[str, int, int], None]


def _pool_context() -> multiprocessing.context.BaseContext:
    # Workers fork from a clean server that imported this module once (models and
    # numpy loaded there), never from the caller: a caller with DDS threads running
    # (a test process, a node) must not be forked.
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([__name__])
    return ctx


def _local_results(tasks: list[tuple], jobs: int, pool) -> Iterator[dict]:
    if jobs == 1 or pool is None:
        return map(run_task, tasks)
    return pool.imap_unordered(run_task, tasks, chunksize=1)


def _cluster_results(tasks: list[tuple], client) -> Iterator[dict]:
    from distributed import KilledWorker, as_completed

    futures = client.map(run_task, tasks, pure=False)
    for future in as_completed(futures):
        try:
            yield future.result()
        except (ImportError, OSError, ConfigError, KilledWorker) as exc:  # the workers' lot
            raise ConfigError("--cluster", "", f"a worker failed ({type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''}); every "
                              "worker needs dualarm installed and the sweep's files") from exc


def run_sweep(cases: Sequence[dict], laws: Sequence[str], config: SweepConfig,
              mode: str = "robust", jobs: int = 1, cluster: str | None = None,
              progress: Progress | None = None) -> dict[str, dict]:
    """Every case with every law, one law after the other (so each law has its own wall
    time): {law: {"results": [...] in case order, "wall_time_s": s}}. With jobs > 1 a
    script must call this under `if __name__ == "__main__":`: worker processes import
    the main module, as with any multiprocessing start method but fork."""
    check_laws(laws)
    if mode not in DIRECTION_MODES:
        raise ValueError(f"unknown direction mode '{mode}' (known: "
                         f"{', '.join(DIRECTION_MODES)})")
    if jobs < 1:
        raise ValueError(f"--jobs must be at least 1, got {jobs}")
    pool = client = None
    try:
        if cluster:
            client = _connect(cluster)
        elif jobs > 1:
            pool = _pool_context().Pool(min(jobs, len(cases)))
        out: dict[str, dict] = {}
        for law in laws:
            tasks = [(case, law, mode, config) for case in cases]
            started = time.perf_counter()
            results = []
            stream = (_cluster_results(tasks, client) if client is not None
                      else _local_results(tasks, jobs, pool))
            for result in stream:
                results.append(result)
                if progress is not None:
                    progress(law, len(results), len(tasks))
            results.sort(key=lambda r: r["case"]["id"])
            out[law] = {"results": results, "wall_time_s": time.perf_counter() - started}
        if pool is not None:
            pool.close()
            pool.join()
        return out
    finally:
        if pool is not None:
            pool.terminate()  # at once on Ctrl-C or an error; a no-op after join()
        if client is not None:
            client.close()


def _connect(address: str):
    """A client of an existing Dask scheduler (tcp://host:port)."""
    from distributed import Client

    try:
        return Client(address, timeout=CLUSTER_CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError) as exc:  # Dask's: no scheduler, a bad address
        raise ConfigError(f"--cluster {address}", "", f"cannot reach a Dask scheduler there "
                          f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                          ) from None


#: How long `--cluster` waits for the scheduler before giving up (s).
CLUSTER_CONNECT_TIMEOUT_S = 10.0


def check_laws(laws: Iterable[str]) -> list[str]:
    names = list(laws)
    if not names:
        raise ConfigError("--laws", "", "give at least one law")
    for name in names:
        if name not in LAWS:
            raise ConfigError("--laws", "", f"unknown law '{name}' (known: {', '.join(LAWS)})")
    return names


# --------------------------------------------------------------------------- outputs


def _fmt(x: float | None, digits: int) -> str:
    return "never" if x is None else f"{x:.{digits}f}"


def case_rows(sweep: dict[str, dict]) -> list[dict]:
    """cases.csv: one row per case and law."""
    rows = []
    for law, entry in sweep.items():
        for r in entry["results"]:
            c = r["case"]
            w = c["wrench"]
            row = {
                "case": c["id"], "law": law, "mode": r["mode"], "kind": c["kind"],
                "first_fault_s": round(c["t1"], 6), "second_fault_s": round(c["t2"], 6),
                "first_joints": _joints(c["s1"]), "second_joints": _joints(c["s2"]),
                "mass_scales": "" if not c["mass"] else ";".join(f"{m:.6g}" for m in c["mass"]),
                "mass_error": mass_error(c),
                "force_n": force_n(c),
                "force_arm": "" if not w else w["arm"] + 1,
                "force_onset_s": "" if not w else round(w["t_s"], 6),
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


def _joints(gains: dict[str, float]) -> str:
    return ";".join(f"{j}={g:g}" for j, g in gains.items())


def mass_error(case: dict) -> float:
    """The largest |plant mass factor - 1| of the case's arms (0: no mass error)."""
    return max((abs(m - 1.0) for m in case["mass"]), default=0.0) if case["mass"] else 0.0


def force_n(case: dict) -> float:
    w = case["wrench"]
    return float(np.linalg.norm(w["force_n"])) if w else 0.0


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
            c = r["case"]
            rec = " / ".join(_fmt(ev["recovery_s"], 2) for ev in r["events"])
            peak = " / ".join(_fmt(ev["peak_deg"], 2) for ev in r["events"])
            mass = "" if not c["mass"] else " / ".join(f"x{m:.2f}" for m in c["mass"])
            lines.append(f"| {c['id']} | {c['kind']} | {_joints(c['s1'])} | "
                         f"{_joints(c['s2'])} | {mass} | {force_n(c):.1f} | {rec} | {peak} | "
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

    for name, x_of, label in (("peak_vs_force.png", force_n, "tool force (N)"),
                              ("peak_vs_mass.png", mass_error, "mass error |scale - 1|")):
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
