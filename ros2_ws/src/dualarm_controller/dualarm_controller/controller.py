"""The controller node's logic without middleware: a joint state in, one command out.

It answers each state once: a state re-sent with a stamp already answered (a
lockstep simulator repeating itself while the graph connects) gets the same
command again without running the law twice, so observers and gains advance
exactly once per control period.

It also checks the time between the states it answers against its own period: the
law integrates with dt = 1 / rate_hz, so states that come at another rate (a
simulator started with another rate_hz) or with gaps (lost states) make it wrong.

Re-entry. A controller that was paused (a stalled process, a busy machine) or whose
commands were lost must not act on the states it missed as if its commands had acted:
in realtime the drives applied their safe action meanwhile, and the law's observers
(ESO, direction estimator, SSMC-TDE) would read the difference as a model error or a
reversed actuator. So before the law runs, the core asks whether the law was in
control over the period that led to this state: the state follows the last one
answered by exactly one period, and the effort the drives report (the torque applied
over that period, as a current-based drive reads it) is the command the law expects
to have acted. If not, the law is resynchronised from what the drives report
(`ControlLaw.resync`: observers restart from the measured state, no estimator update
pairs a command with motion it did not cause) and takes the arm up again along a
re-entry blend: the reference is offset so that it starts at the measured state and
merges into the study's reference with bounded acceleration (`ReentryBlend`), instead
of a saturated lunge at a reference that moved on while nobody was in control.

A state is answered only in sequence: a stamp more than `max_jump_s` away from the last
one answered (forwards, or any step back) is taken only once the next state confirms
it, so one stray message cannot move the controller's time; a confirmed step back is a
new run (a restarted simulator) and resets the law. A controller whose first state is
not the run's first (t > 0: it was restarted, or started after the simulator) takes the
arm up along the blend too; at t = 0 a study starts at rest on q_d(0), as the paper's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualarm_description.reference import Reference
from dualarm_msgs_util.errors import RefusedInput
from dualarm_msgs_util.stamps import ns_to_s

from .laws import ControlLaw
from .reentry import ReentryBlend, ReentryConfig

#: The stamps of two consecutive states may differ from one period by this fraction of
#: it before the gap counts as off-period. A simulator's sim-time stamps are exact;
#: 1 % still flags 100 Hz against 101 Hz.
PERIOD_TOLERANCE = 0.01
#: A measured position or velocity beyond these (rad, rad/s) is a sensor fault, not a
#: state: far beyond any arm, and below where the nominal model's C(q, dq) dq (which
#: grows as dq^2) and the law's products stop being meaningful numbers.
MAX_PLAUSIBLE_POSITION_RAD = 1e4
MAX_PLAUSIBLE_VELOCITY_RAD_S = 1e4
#: The signal the core adds to the law's internals: the study's reference position.
REFERENCE_SIGNAL = "q_d"


@dataclass(frozen=True)
class ControlOutput:
    stamp_ns: int
    torque_nm: np.ndarray
    signals: dict[str, np.ndarray]
    repeated: bool = False
    #: The time since the previous state answered (ns) when it is not one period, else None.
    off_period_ns: int | None = None
    #: Why the law was resynchronised before this state ("gap", "commands not applied",
    #: "new run"; "joined": the first state answered is not the run's first), else None.
    resynced: str | None = None


class ControllerCore:
    """A law, its reference, its period, and the bookkeeping of which state was answered."""

    def __init__(self, law: ControlLaw, reference: Reference, period_ns: int,
                 reentry: ReentryConfig | None = None) -> None:
        if period_ns <= 0:
            raise ValueError(f"the control period must be > 0 ns, got {period_ns}")
        self.law = law
        self.reference = reference
        self.period_ns = int(period_ns)
        self.reentry = reentry or ReentryConfig()
        self._max_jump_ns = int(round(self.reentry.max_jump_s * 1e9))
        self.blend = ReentryBlend(self.reentry)
        self.started = False
        self.last: ControlOutput | None = None
        self._failure_reported = False
        #: An out-of-sequence stamp waiting for the next state to confirm it.
        self._candidate_ns: int | None = None
        #: Resynchronisations so far, by reason.
        self.resyncs: dict[str, int] = {}

    def on_state(self, q: np.ndarray, dq: np.ndarray, stamp_ns: int,
                 effort_nm: np.ndarray | None = None) -> ControlOutput | None:
        """The command answering this state; None when the state is out of sequence and
        not (yet) confirmed. `effort_nm` is what the drives report they applied over the
        period that led to the state (None: not reported, so lost commands go unseen).

        Raises:
            RefusedInput: a negative stamp or an implausible position or velocity.
        """
        if stamp_ns < 0:
            raise RefusedInput("negative stamp", f"stamp {stamp_ns} ns is before t = 0")
        if not (float(np.max(np.abs(q))) <= MAX_PLAUSIBLE_POSITION_RAD
                and float(np.max(np.abs(dq))) <= MAX_PLAUSIBLE_VELOCITY_RAD_S):
            raise RefusedInput("implausible state", (
                f"|q| or |dq| beyond {MAX_PLAUSIBLE_POSITION_RAD:g} rad, "
                f"{MAX_PLAUSIBLE_VELOCITY_RAD_S:g} rad/s: a sensor fault, not a state"))
        last = self.last
        if last is not None and stamp_ns == last.stamp_ns:
            return ControlOutput(stamp_ns, last.torque_nm, last.signals, True)
        resync = None
        if not self.started:
            self.law.reset(q, dq)
            self.started = True
            if stamp_ns > 0:  # joining a run under way (a restart): take the arm up gently
                resync = "joined"
        else:
            step = stamp_ns - last.stamp_ns
            if not 0 < step <= self._max_jump_ns:
                if not self._confirms(stamp_ns):
                    self._candidate_ns = stamp_ns
                    return None
                if step < 0:
                    resync = "new run"
            self._candidate_ns = None
            if resync is None:
                resync = self._why_resync(step, effort_nm)
        off_period = None if last is None else self._off_period(stamp_ns - last.stamp_ns)
        t_s = ns_to_s(stamp_ns)
        reference = self.reference.evaluate(t_s)
        if resync == "new run":
            self.law.reset(q, dq)
            self.blend.stop()
        elif resync == "joined":
            self.blend.start(t_s, q, dq, reference)
        elif resync is not None:
            self.law.resync(q, dq, effort_nm)
            self.blend.start(t_s, q, dq, reference)
        if resync is not None:
            self.resyncs[resync] = self.resyncs.get(resync, 0) + 1
        q_d, dq_d, ddq_d = self.blend.apply(t_s, reference)
        torque = self.law.compute(q, dq, q_d, dq_d, ddq_d)
        signals = {name: np.array(self.law.internals[name]) for name in self.law.internal_names}
        signals[REFERENCE_SIGNAL] = reference[0]
        self.last = ControlOutput(stamp_ns, torque, signals, off_period_ns=off_period,
                                  resynced=resync)
        return self.last

    def _confirms(self, stamp_ns: int) -> bool:
        """This state follows the waiting out-of-sequence one (a re-send counts)."""
        candidate = self._candidate_ns
        return candidate is not None and 0 <= stamp_ns - candidate <= self._max_jump_ns

    def _why_resync(self, step_ns: int, effort_nm: np.ndarray | None) -> str | None:
        """Why the law was not in control over the period that led to this state: states
        were missed, or the drives applied something other than the law's command."""
        if step_ns > (1.0 + PERIOD_TOLERANCE) * self.period_ns:
            return "gap"
        if effort_nm is not None:
            expected = self.law.expected_applied_nm()
            tolerance = self.reentry.applied_tolerance_nm * (1.0 + np.abs(expected))
            if not bool(np.all(np.abs(effort_nm - expected) <= tolerance)):
                return "commands not applied"
        return None

    def _off_period(self, gap_ns: int) -> int | None:
        """`gap_ns` if it is not one period (within PERIOD_TOLERANCE), else None."""
        return gap_ns if abs(gap_ns - self.period_ns) > PERIOD_TOLERANCE * self.period_ns else None

    @property
    def failure(self) -> str | None:
        return self.law.failure

    def new_failure(self) -> str | None:
        """The law's failure the first time it is asked for after it happened, else None:
        a failure is reported once, however many states follow."""
        if self.law.failure is None or self._failure_reported:
            return None
        self._failure_reported = True
        return self.law.failure
