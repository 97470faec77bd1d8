"""Rebuild a run from the graph's messages, keyed by stamp.

The live study collector and the bag reader both feed decoded messages in here,
so a run read back from a bag and the run observed live become the same arrays
(and therefore the same metrics) by construction of one code path.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dualarm_msgs_util.stamps import ns_to_s
from dualarm_sim.faults import SchedulePhase, schedule_phase, schedule_phases_of

from .metrics import PhaseSpan, RunSamples, phase_spans

LIMIT_KINDS = ("position", "velocity")  # see dualarm_sim.plant.LIMIT_KINDS
#: Event times are stamps in seconds: equal within this (s), far below a control period.
STAMP_TOLERANCE_S = 1e-12


@dataclass
class RunAssembler:
    """Accumulate one controller's run; arrays come out in stamp order."""

    joint_names: list[str]
    n_arms: int
    states: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    commands: dict[int, np.ndarray] = field(default_factory=dict)
    internals: dict[int, dict[str, np.ndarray]] = field(default_factory=dict)
    truth: dict[int, dict[str, np.ndarray]] = field(default_factory=dict)
    fault_messages: list[SchedulePhase] = field(default_factory=list)  # the schedule's
    _indices: set[int] = field(default_factory=set, repr=False)  # of fault_messages
    events: list[dict] = field(default_factory=list)

    def add_state(self, stamp_ns: int, q: np.ndarray, dq: np.ndarray) -> None:
        self.states[stamp_ns] = (np.asarray(q, float), np.asarray(dq, float))

    def add_command(self, stamp_ns: int, torque_nm: np.ndarray) -> None:
        self.commands[stamp_ns] = np.asarray(torque_nm, float)

    def add_internals(self, stamp_ns: int, signals: dict[str, np.ndarray]) -> None:
        self.internals[stamp_ns] = signals

    def add_truth(self, stamp_ns: int, signals: dict[str, np.ndarray]) -> None:
        self.truth[stamp_ns] = signals

    def add_fault(self, msg: Any) -> None:
        """Keep a /scenario/faults message of the schedule (a hand-set one names no phase),
        once per index (it may also have come on /scenario/schedule).

        Raises:
            ConfigError: naming the field of a malformed message.
        """
        phase = schedule_phase(msg)
        if phase is not None:
            self._keep(phase)

    def add_schedule(self, msg: Any) -> None:
        """Keep the messages of a one-message schedule (/scenario/schedule) not already
        kept: the whole schedule, however long (/scenario/faults' latched history keeps
        its last 100 messages for a late reader).

        Raises:
            ConfigError: naming the field of a malformed message.
        """
        for phase in schedule_phases_of(msg):
            self._keep(phase)

    def _keep(self, phase: SchedulePhase) -> None:
        if phase.index not in self._indices:
            self._indices.add(phase.index)
            self.fault_messages.append(phase)

    def add_event(self, text: str) -> None:
        self.events.append(json.loads(text))

    def _first(self, *names: str) -> dict | None:
        """The earliest event of these kinds (by sim time, then by arrival)."""
        found = [e for e in self.events if e.get("event") in names]
        return min(found, key=lambda e: float(e["t_s"])) if found else None

    def _stop(self) -> tuple[dict | None, dict | None]:
        """(the law's stop, the plant's fault) as the headless study ends a run: whichever
        comes first ends it and the other never happened. A plant fault at t ends the step
        before t, so a divergence declared at t itself (on the kept state) does not count."""
        law = self._first("diverged", "controller_failure")
        plant = self._first("plant_fault")
        if law is not None and plant is not None:
            if float(plant["t_s"]) <= float(law["t_s"]):
                return None, plant
            return law, None
        return law, plant

    @property
    def diverged_at_s(self) -> float | None:
        law, _ = self._stop()
        return None if law is None else float(law["t_s"])

    @property
    def divergence_reason(self) -> str | None:
        law, _ = self._stop()
        return None if law is None else str(law.get("reason", law.get("event")))

    @property
    def plant_fault(self) -> dict | None:
        """The simulator's earliest "plant_fault" event ({"t_s", "reason"}) unless the law
        stopped the run before it."""
        _, plant = self._stop()
        if plant is None:
            return None
        return {"t_s": float(plant["t_s"]), "reason": str(plant.get("reason", ""))}

    @property
    def stopped_at_s(self) -> float | None:
        """When the run ended before the scenario's end (divergence or plant fault), else None."""
        law, plant = self._stop()
        stop = law or plant
        return None if stop is None else float(stop["t_s"])

    @property
    def joint_limit_hits(self) -> dict[str, dict[str, int]]:
        """Hits per kind and joint, from the simulator's "joint_limit" events (each carries
        the count so far; a joint's later hits are reported at most once a second)."""
        out = {kind: {j: 0 for j in self.joint_names} for kind in LIMIT_KINDS}
        stop = self.stopped_at_s
        for e in self.events:
            kind, joint = e.get("kind"), e.get("joint")
            if stop is not None and float(e.get("t_s", 0.0)) > stop + STAMP_TOLERANCE_S:
                continue  # after the run's end: the headless study never took that step
            if e.get("event") == "joint_limit" and kind in out and joint in out[kind]:
                out[kind][joint] = max(out[kind][joint], int(e.get("count", 1)))
        return out

    def complete_stamps(self) -> list[int]:
        """Stamps with a state, its command and the controller's internals, before the run
        stopped (divergence or plant fault)."""
        stamps = sorted(s for s in self.states if s in self.commands and s in self.internals)
        t_stop = self.stopped_at_s
        if t_stop is not None:
            stamps = [s for s in stamps if ns_to_s(s) < t_stop - STAMP_TOLERANCE_S]
        return stamps

    def samples(self) -> RunSamples:
        stamps = self.complete_stamps()
        nv = len(self.joint_names)

        def stack(rows: list[np.ndarray]) -> np.ndarray:
            return np.array(rows, dtype=float).reshape(len(stamps), nv)

        def signal(name: str, source: dict[int, dict[str, np.ndarray]]) -> np.ndarray | None:
            if not stamps or any(name not in source.get(s, {}) for s in stamps):
                return None
            return stack([source[s][name] for s in stamps])

        # The metrics use the truth: the simulator's true q (and dq) where its ground truth
        # for the stamp carries it (/joint_states has what the sensors read, sensors.py).
        q = stack([self.truth.get(s, {}).get("q", self.states[s][0]) for s in stamps])
        dq = stack([self.truth.get(s, {}).get("dq", self.states[s][1]) for s in stamps])
        # Every signal the controller published for each stamp (q_d is the reference).
        names = [n for n in (self.internals[stamps[0]] if stamps else {}) if n != "q_d"]
        internals = {n: v for n in names if (v := signal(n, self.internals)) is not None}
        q_d = signal("q_d", self.internals)
        if q_d is None:
            q_d = np.full_like(q, np.nan)
        nominal = internals.get("nominal_accel")
        true_accel = signal("true_accel", self.truth)
        true_dist = (true_accel - nominal
                     if true_accel is not None and nominal is not None else None)
        e_s = internals.get("e_s")
        return RunSamples(
            t_s=np.array([ns_to_s(s) for s in stamps]),
            e_rad=q - q_d,
            e_s_rad=e_s if e_s is not None else np.full_like(q, np.nan),
            torque_nm=stack([self.commands[s] for s in stamps]),
            n_arms=self.n_arms,
            nussbaum_gain=internals.get("nussbaum_gain"),
            eso_disturbance=internals.get("eso_disturbance"),
            true_disturbance=true_dist,
            diverged_at_s=self.diverged_at_s,
            q_rad=q,
            q_d_rad=q_d,
            joint_names=tuple(self.joint_names),
            plant_fault=self.plant_fault,
            joint_limit_hits=self.joint_limit_hits,
            divergence_reason=self.divergence_reason,
            dq_rad_s=dq,
            direction_gain=signal("direction_gain", self.truth),
            internals=internals,
        )

    def phases(self, end_s: float) -> list[PhaseSpan]:
        """The phases of the scenario's fault schedule as it arrived (metrics.phase_spans)."""
        return phase_spans(self.fault_messages, self.joint_names, end_s)
