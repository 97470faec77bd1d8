"""The controller node's logic without middleware: a joint state in, one command out.

It answers each state once: a state re-sent with a stamp already answered (a
lockstep simulator repeating itself while the graph connects) gets the same
command again without running the law twice, so observers and gains advance
exactly once per control period.

It also checks the time between the states it answers against its own period: the
law integrates with dt = 1 / rate_hz, so states that come at another rate (a
simulator started with another rate_hz) or with gaps (lost states) make it wrong.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualarm_msgs_util.stamps import ns_to_s
from dualarm_sim.scenario import Reference

from .laws import ControlLaw

#: The stamps of two consecutive states may differ from one period by this fraction of
#: it before the gap counts as off-period. A simulator's sim-time stamps are exact;
#: 1 % still flags 100 Hz against 101 Hz.
PERIOD_TOLERANCE = 0.01


@dataclass(frozen=True)
class ControlOutput:
    stamp_ns: int
    torque_nm: np.ndarray
    signals: dict[str, np.ndarray]
    repeated: bool = False
    #: The time since the previous state answered (ns) when it is not one period, else None.
    off_period_ns: int | None = None


class ControllerCore:
    """A law, its reference, its period, and the bookkeeping of which state was answered."""

    def __init__(self, law: ControlLaw, reference: Reference, period_ns: int) -> None:
        if period_ns <= 0:
            raise ValueError(f"the control period must be > 0 ns, got {period_ns}")
        self.law = law
        self.reference = reference
        self.period_ns = int(period_ns)
        self.started = False
        self.last: ControlOutput | None = None
        self._failure_reported = False

    def on_state(self, q: np.ndarray, dq: np.ndarray, stamp_ns: int) -> ControlOutput:
        if self.last is not None and stamp_ns == self.last.stamp_ns:
            return ControlOutput(stamp_ns, self.last.torque_nm, self.last.signals, True)
        off_period = None if self.last is None else self._off_period(stamp_ns - self.last.stamp_ns)
        if not self.started:
            self.law.reset(q, dq)
            self.started = True
        q_d, dq_d, ddq_d = self.reference.evaluate(ns_to_s(stamp_ns))
        torque = self.law.compute(q, dq, q_d, dq_d, ddq_d)
        signals = {name: np.array(self.law.internals[name]) for name in self.law.internal_names}
        signals["q_d"] = q_d
        self.last = ControlOutput(stamp_ns, torque, signals, off_period_ns=off_period)
        return self.last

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
