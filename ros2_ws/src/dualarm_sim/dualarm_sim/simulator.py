"""The simulator's logic without middleware: commands in, one control period, state out.

The node wraps this class; tests drive it directly. It owns the plant, the fault
schedule and the command gate: a command is accepted only if it names exactly the
simulated joints with finite values, otherwise it is rejected with a reason and
counted by kind (`rejected`, a fixed set of keys whatever the input).

Stamps: with `max_command_age_ns` set (realtime mode), a named command must answer a
state the simulator has published, not long ago: a stamp after the current sim time
("future stamp": another clock, a replay) or older than the limit ("stale stamp": a
controller that was frozen, a queue that drained late) is refused. The limit is never
shorter than one control period, so the answer to the previous state always counts
as fresh. A zero stamp is the state at t = 0, checked like any other (a hostile
publisher sending stamp 0 bypassed the check when zero meant "unstamped"); only the
ros2_control Float64MultiArray commands carry no stamp at all. Lockstep leaves the limit
unset: there the node advances only on the exact stamp of the state it published.

Without a valid recent command the drive applies the safe action (safe_action.py;
by default it stops the arm on a ramp and holds it with a PD plus gravity
compensation from the nominal model). The effort reported with a state is the
torque really applied over the period that led to it, after saturation: the
command, or the safe torque while the safe action is in force.

Sensors (sensors.py, the description's `sensors` block): the state to publish is
the sensor's reading (`measured_q_rad`, `measured_dq_rad_s`, taken once per period),
and the torque applied is the command the actuation delay releases; StepResult keeps
the truth. Without the block both are exact, as before.
"""

from __future__ import annotations

import bisect
import dataclasses
from collections import Counter
from dataclasses import dataclass

import numpy as np

from dualarm_description.model import MultiArmModel, build_model
from dualarm_msgs_util.errors import RefusedInput
from dualarm_msgs_util.stamps import ns_to_s

from .faults import FaultMessage
from .plant import MultiArmPlant
from .safe_action import SafeAction, SafeSettings
from .scenario import FaultState, healthy_faults
from .sensors import make_sensor

#: Realtime: a named command answering a state older than this is stale (s). A
#: controller answering the latest state produces an age of about its latency: 0 or
#: 1 period at 100 Hz; 5 periods leave room for a loaded machine.
DEFAULT_MAX_COMMAND_AGE_S = 0.05
#: A refusal lists at most this many joint names (a command may name thousands).
MAX_LISTED_NAMES = 6
#: A command naming more joints than this is refused from its length alone, before a
#: name is read (a million names cost the realtime loop 50 ms to look up).
MAX_COMMAND_NAMES = 1024
#: Fault messages other than the scenario's schedule waiting for their onset, at most: a
#: flood of valid messages with future onsets grew the schedule (and the cost of each new
#: message) without bound. The ones due soonest are kept, so a flood due far ahead cannot
#: block a fault due now. (Schedule messages, at most faults.MAX_SCHEDULE_MESSAGES by
#: their distinct indices, are kept apart from this bound.)
MAX_PENDING_FAULTS = 1000


class FaultRejected(RefusedInput):
    """A valid fault message the simulator does not keep: MAX_PENDING_FAULTS others wait,
    none due later than it."""

    def __init__(self, message: str) -> None:
        super().__init__("not kept", message)


class CommandRejected(RefusedInput):
    """An effort command that cannot be applied; the message says why, `kind` says which
    of a fixed set of reasons it is (for counting and throttled logging)."""


def _onset_of(message: FaultMessage) -> float:
    return message.onset_s


def _listed(names: list[str]) -> str:
    """Joint names for a message, the first MAX_LISTED_NAMES of them."""
    if len(names) <= MAX_LISTED_NAMES:
        return str(names)
    return f"{names[:MAX_LISTED_NAMES]} (+{len(names) - MAX_LISTED_NAMES} more)"


@dataclass(frozen=True)
class StepResult:
    """What one control period applied (for the ground-truth topic and for tests)."""

    t_ns: int
    torque_nm: np.ndarray        # sat(command) the drive was told to produce
    true_accel: np.ndarray       # q'' of the plant at the start of the period (truth)
    direction_gain: np.ndarray   # Pi during the period (truth)
    safe: bool                   # True when the safe torque was applied
    #: Why the plant could not integrate this period (it kept its last finite state), or None.
    plant_fault: str | None = None
    #: (joint, "position" | "velocity") of each joint that reached a limit in this period.
    limit_hits: tuple[tuple[str, str], ...] = ()
    #: The true state at the start of the period (what the metrics use).
    q_rad: np.ndarray | None = None
    dq_rad_s: np.ndarray | None = None


class SimulatorCore:
    """Plant + fault schedule + command gate, advanced one control period at a time."""

    def __init__(self, plant: MultiArmPlant, period_ns: int, safe_damping_nm_s_rad: float,
                 q0_rad: np.ndarray, *, safe: SafeSettings | None = None,
                 nominal: MultiArmModel | None = None,
                 max_command_age_ns: int | None = None) -> None:
        """`safe` sets the safe action's policy and hold gains (its brake damping is
        `safe_damping_nm_s_rad`); `nominal` is the model it compensates gravity with
        (default: built from the plant's description without the plant's errors)."""
        if period_ns <= 0:
            raise ValueError(f"period_ns must be > 0, got {period_ns}")
        self.plant = plant
        self.period_ns = int(period_ns)
        self.joint_names = list(plant.arms.joint_names)
        self.arm_names = plant.arms.description.arm_names
        self._index = {n: i for i, n in enumerate(self.joint_names)}
        nominal = nominal or build_model(plant.arms.description)
        if nominal.joint_names != self.joint_names:
            raise ValueError("the nominal model's joints differ from the plant's")
        self.safe = SafeAction(nominal, dataclasses.replace(
            safe or SafeSettings(), safe_damping_nm_s_rad=float(safe_damping_nm_s_rad)))
        self.max_command_age_ns = max_command_age_ns
        self.applied_nm = np.zeros(len(self.joint_names))  # torque of the last period
        self.t_ns = 0
        self.step_count = 0
        self.plant_faults = 0  # periods the plant could not integrate (state kept)
        self.faults: FaultState = healthy_faults(len(self.joint_names), len(self.arm_names))
        self._schedule: list[FaultMessage] = []  # pending, by onset, then arrival
        self._others = 0  # of them, messages that are no schedule message
        self.schedule_expected: int | None = None
        self._schedule_seen: set[int] = set()
        self.rejected: Counter[str] = Counter()
        self.command_nm: np.ndarray | None = None
        self.command_stamp_ns: int | None = None
        plant.reset(q0_rad)
        plant.apply_faults(self.faults)
        self.sensor = make_sensor(plant.arms.description.sensors, self.joint_names,
                                  ns_to_s(self.period_ns))
        self._measure()

    def _measure(self) -> None:
        """Read the sensor once for the state just reached (publishing may repeat)."""
        q, dq = self.sensor.measure(self.plant.q_rad, self.plant.dq_rad_s)
        self.measured_q_rad, self.measured_dq_rad_s = np.array(q), np.array(dq)

    @property
    def t_s(self) -> float:
        return ns_to_s(self.t_ns)

    # -- inputs ------------------------------------------------------------------------------
    def validate_named(self, names: list[str], efforts: list[float] | np.ndarray) -> np.ndarray:
        """The command in simulator joint order; CommandRejected names what is wrong."""
        # Counts first: a command naming a million joints is refused before it is read.
        if len(names) != len(efforts):
            raise CommandRejected("length", f"{len(names)} joint names but {len(efforts)} "
                                            f"efforts")
        if len(names) > MAX_COMMAND_NAMES:
            raise CommandRejected("length", f"{len(names)} joint names for "
                                            f"{len(self.joint_names)} joints")
        values = np.asarray(efforts, dtype=float).reshape(-1)
        unknown = [n for n in names if n not in self._index]
        if unknown:
            raise CommandRejected("unknown joint", f"unknown joints {_listed(unknown)}")
        if len(set(names)) != len(names):
            raise CommandRejected("duplicate joint", "a joint is named twice")
        missing = [n for n in self.joint_names if n not in names]
        if missing:
            raise CommandRejected("missing joint", f"missing joints {_listed(missing)}")
        bad = [n for n, v in zip(names, values, strict=True) if not np.isfinite(v)]
        if bad:
            raise CommandRejected("non-finite", f"non-finite effort for joints {_listed(bad)}")
        out = np.empty(len(self.joint_names))
        out[[self._index[n] for n in names]] = values
        return out

    def offer_command(self, names: list[str], efforts: list[float] | np.ndarray,
                      stamp_ns: int | None) -> None:
        """Take a named command (answering the state stamped `stamp_ns`) or count why not."""
        try:
            command = self.validate_named(names, efforts)
            if self.max_command_age_ns is not None and stamp_ns is not None:
                self.check_stamp(stamp_ns)
        except CommandRejected as exc:
            self.rejected[exc.kind] += 1
            raise
        self.command_nm = command
        self.command_stamp_ns = stamp_ns

    def check_stamp(self, stamp_ns: int) -> None:
        """CommandRejected unless `stamp_ns` is a state of the last `max_command_age_ns`."""
        if stamp_ns > self.t_ns:
            raise CommandRejected("future stamp", f"future stamp: answers t = "
                                  f"{ns_to_s(stamp_ns):.6g} s, the simulator is at "
                                  f"t = {self.t_s:.6g} s")
        limit_ns = max(self.max_command_age_ns or 0, self.period_ns)
        if self.t_ns - stamp_ns > limit_ns:
            raise CommandRejected("stale stamp", f"stale stamp: answers t = "
                                  f"{ns_to_s(stamp_ns):.6g} s, {ns_to_s(self.t_ns - stamp_ns):.6g}"
                                  f" s before the simulator's t = {self.t_s:.6g} s (limit "
                                  f"{ns_to_s(limit_ns):g} s)")

    def offer_arm_command(self, joints: list[str], data: list[float] | np.ndarray) -> None:
        """A ros2_control-style command for one arm (`joints` order); other arms keep theirs."""
        try:
            if len(joints) != len(data):  # before reading a value of a huge message
                raise CommandRejected("length", f"{len(data)} values for {len(joints)} "
                                                f"joints")
            values = np.asarray(data, dtype=float).reshape(-1)
            unknown = [n for n in joints if n not in self._index]
            if unknown:
                raise CommandRejected("unknown joint", f"unknown joints {_listed(unknown)}")
            if not np.all(np.isfinite(values)):
                raise CommandRejected("non-finite", "non-finite effort")
        except CommandRejected as exc:
            self.rejected[exc.kind] += 1
            raise
        base = self.command_nm.copy() if self.command_nm is not None else np.zeros(
            len(self.joint_names))
        base[[self._index[n] for n in joints]] = values
        self.command_nm = base
        self.command_stamp_ns = None

    def add_fault(self, message: FaultMessage) -> FaultMessage | None:
        """Schedule a fault message; a message whose onset has passed applies at the next
        step. Returns the message it pushed out of the schedule, if any.

        A schedule message is kept (once per index); of the others at most
        MAX_PENDING_FAULTS wait, those due soonest: a new one due before the latest of
        them pushes that one out.

        Raises:
            FaultRejected: MAX_PENDING_FAULTS others wait, none due later than `message`.
        """
        if message.index is not None:
            if message.index in self._schedule_seen:
                return None  # a re-sent schedule (late joiner, replay): already known
            self.schedule_expected = message.count
            self._schedule_seen.add(message.index)
            bisect.insort(self._schedule, message, key=_onset_of)
            return None
        evicted = None
        if self._others >= MAX_PENDING_FAULTS:
            latest = next(i for i in range(len(self._schedule) - 1, -1, -1)
                          if self._schedule[i].index is None)
            if message.onset_s >= self._schedule[latest].onset_s:
                raise FaultRejected(f"{self._others} fault messages already wait for their "
                                    f"onset (at most {MAX_PENDING_FAULTS}), all due by "
                                    f"t = {self._schedule[latest].onset_s:g} s")
            evicted = self._schedule.pop(latest)
            self._others -= 1
        bisect.insort(self._schedule, message, key=_onset_of)
        self._others += 1
        return evicted

    def knows(self, message: FaultMessage) -> bool:
        """`message` is a schedule message whose index was taken already."""
        return message.index is not None and message.index in self._schedule_seen

    @property
    def pending_faults(self) -> int:
        """Fault messages waiting for their onset (schedule messages included)."""
        return len(self._schedule)

    def faults_before(self, onset_s: float) -> FaultState:
        """The fault state a message with this onset will follow: that of the last pending
        message due at or before it, else the state in force now."""
        k = bisect.bisect_right(self._schedule, onset_s, key=_onset_of)
        return self._schedule[k - 1].state if k else self.faults

    @property
    def schedule_complete(self) -> bool:
        return self.schedule_expected is not None and len(
            self._schedule_seen) >= self.schedule_expected

    def _apply_due_faults(self) -> None:
        k = bisect.bisect_right(self._schedule, self.t_s, key=_onset_of)
        if not k:
            return
        due, self._schedule = self._schedule[:k], self._schedule[k:]
        self._others -= sum(m.index is None for m in due)
        for message in due:
            self.faults = message.state
        self.plant.apply_faults(self.faults)

    # -- one period --------------------------------------------------------------------------
    def reported_effort_nm(self) -> np.ndarray:
        """What a current-based drive reports: the torque it applied over the last period
        (the command or the safe torque, after saturation; zeros before the first)."""
        return self.applied_nm.copy()

    def step(self, use_command: bool = True) -> StepResult:
        """Advance one period with the held command, or the safe torque."""
        self._apply_due_faults()
        plant = self.plant
        safe = not use_command or self.command_nm is None
        if safe:
            # The drive's own action, not delayed; it fills the actuation delay line.
            torque = plant.saturate(self.safe.torque_nm(plant.q_rad, plant.dq_rad_s, self.t_s))
            self.sensor.actuate(torque)
        else:
            self.safe.release()
            torque = plant.saturate(self.sensor.actuate(self.command_nm))
        self.applied_nm = torque
        drive = plant.drive_torque_nm(torque)
        q, dq = plant.q_rad.copy(), plant.dq_rad_s.copy()
        true_accel = plant.acceleration(q, dq, drive)
        gain = plant.direction_gain.copy()
        fault = plant.step(torque, ns_to_s(self.period_ns))
        if fault is not None:
            self.plant_faults += 1
        hits = tuple((self.joint_names[i], kind) for i, kind in plant.new_limit_hits)
        result = StepResult(self.t_ns, torque, true_accel, gain, safe, fault, hits, q, dq)
        self.t_ns += self.period_ns
        self.step_count += 1
        self._measure()
        return result
