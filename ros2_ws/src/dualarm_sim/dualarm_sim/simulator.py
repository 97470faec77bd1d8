"""The simulator's logic without middleware: commands in, one control period, state out.

The node wraps this class; tests drive it directly. It owns the plant, the fault
schedule and the command gate: a command is accepted only if it names exactly the
simulated joints with finite values, otherwise it is rejected with a reason and
counted. Without a valid recent command the drive applies a defined safe torque,
dynamic braking tau = -D dq (what a drive does when it loses its set-point).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from .faults import FaultMessage
from .plant import MultiArmPlant
from .scenario import FaultState, healthy_faults
from .study import ns_to_s


class CommandRejected(ValueError):
    """An effort command that cannot be applied; the message says why."""


@dataclass(frozen=True)
class StepResult:
    """What one control period applied (for the ground-truth topic and for tests)."""

    t_ns: int
    torque_nm: np.ndarray        # sat(command) the drive was told to produce
    true_accel: np.ndarray       # q'' of the plant at the start of the period (truth)
    direction_gain: np.ndarray   # Pi during the period (truth)
    safe: bool                   # True when the safe torque was applied


class SimulatorCore:
    """Plant + fault schedule + command gate, advanced one control period at a time."""

    def __init__(self, plant: MultiArmPlant, period_ns: int, safe_damping_nm_s_rad: float,
                 q0_rad: np.ndarray) -> None:
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        self.plant = plant
        self.period_ns = int(period_ns)
        self.joint_names = list(plant.arms.joint_names)
        self.arm_names = plant.arms.description.arm_names
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        self.safe_damping = float(safe_damping_nm_s_rad)
        self.t_ns = 0
        self.step_count = 0
        self.faults: FaultState = healthy_faults(len(self.joint_names), len(self.arm_names))
        self._schedule: list[FaultMessage] = []
        self.schedule_expected: int | None = None
        self._schedule_seen: set[int] = set()
        self.rejected: Counter[str] = Counter()
        self.command_nm: np.ndarray | None = None
        self.command_stamp_ns: int | None = None
        plant.reset(q0_rad)
        plant.apply_faults(self.faults)

    @property
    def t_s(self) -> float:
        return ns_to_s(self.t_ns)

    # -- inputs ------------------------------------------------------------------------------
    def validate_named(self, names: list[str], efforts: list[float] | np.ndarray) -> np.ndarray:
        """The command in simulator joint order; CommandRejected names what is wrong."""
        values = np.asarray(efforts, dtype=float).reshape(-1)
        if len(names) != values.size:
            raise CommandRejected(f"{len(names)} joint names but {values.size} efforts")
        unknown = [n for n in names if n not in self._index]
        if unknown:
            raise CommandRejected(f"unknown joints {unknown}")
        if len(set(names)) != len(names):
            raise CommandRejected("a joint is named twice")
        missing = [n for n in self.joint_names if n not in names]
        if missing:
            raise CommandRejected(f"missing joints {missing}")
        bad = [n for n, v in zip(names, values, strict=True) if not np.isfinite(v)]
        if bad:
            raise CommandRejected(f"non-finite effort for joints {bad}")
        out = np.empty(len(self.joint_names))
        out[[self._index[n] for n in names]] = values
        return out

    def offer_command(self, names: list[str], efforts: list[float] | np.ndarray,
                      stamp_ns: int | None) -> None:
        """Take a named command (answering the state stamped `stamp_ns`) or count why not."""
        try:
            self.command_nm = self.validate_named(names, efforts)
        except CommandRejected as exc:
            self.rejected[str(exc)] += 1
            raise
        self.command_stamp_ns = stamp_ns

    def offer_arm_command(self, joints: list[str], data: list[float] | np.ndarray) -> None:
        """A ros2_control-style command for one arm (`joints` order); other arms keep theirs."""
        values = np.asarray(data, dtype=float).reshape(-1)
        try:
            if len(joints) != values.size:
                raise CommandRejected(f"{values.size} values for {len(joints)} joints")
            unknown = [n for n in joints if n not in self._index]
            if unknown:
                raise CommandRejected(f"unknown joints {unknown}")
            if not np.all(np.isfinite(values)):
                raise CommandRejected("non-finite effort")
        except CommandRejected as exc:
            self.rejected[str(exc)] += 1
            raise
        base = self.command_nm.copy() if self.command_nm is not None else np.zeros(
            len(self.joint_names))
        base[[self._index[n] for n in joints]] = values
        self.command_nm = base
        self.command_stamp_ns = None

    def add_fault(self, message: FaultMessage) -> None:
        """Schedule a fault message; a message whose onset has passed applies at the next step."""
        if message.index is not None:
            self.schedule_expected = message.count
            if message.index in self._schedule_seen:
                return  # a re-sent schedule (late joiner, replay): already known
            self._schedule_seen.add(message.index)
        self._schedule.append(message)
        self._schedule.sort(key=lambda m: m.onset_s)

    def faults_before(self, onset_s: float) -> FaultState:
        """The fault state a message with this onset will follow: that of the last pending
        message due at or before it, else the state in force now."""
        before = [m for m in self._schedule if m.onset_s <= onset_s]
        return before[-1].state if before else self.faults

    @property
    def schedule_complete(self) -> bool:
        return self.schedule_expected is not None and len(
            self._schedule_seen) >= self.schedule_expected

    def _apply_due_faults(self) -> None:
        t = self.t_s
        due = [m for m in self._schedule if m.onset_s <= t]
        if not due:
            return
        self._schedule = [m for m in self._schedule if m.onset_s > t]
        for message in due:
            self.faults = message.state
        self.plant.apply_faults(self.faults)

    # -- one period --------------------------------------------------------------------------
    def reported_effort_nm(self) -> np.ndarray:
        """What a current-based drive reports: the commanded torque after saturation."""
        if self.command_nm is None:
            return np.zeros(len(self.joint_names))
        return self.plant.saturate(self.command_nm)

    def step(self, use_command: bool = True) -> StepResult:
        """Advance one period with the held command, or the safe torque."""
        self._apply_due_faults()
        plant = self.plant
        safe = not use_command or self.command_nm is None
        torque = (-self.safe_damping * plant.dq_rad_s) if safe else self.command_nm
        torque = plant.saturate(torque)
        drive = plant.drive_torque_nm(torque)
        true_accel = plant.acceleration(plant.q_rad, plant.dq_rad_s, drive)
        result = StepResult(self.t_ns, torque, true_accel, plant.direction_gain.copy(), safe)
        plant.step(torque, ns_to_s(self.period_ns))
        self.t_ns += self.period_ns
        self.step_count += 1
        return result
