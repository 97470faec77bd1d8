"""The controller node's logic without middleware: a joint state in, one command out.

It answers each state once: a state re-sent with a stamp already answered (a
lockstep simulator repeating itself while the graph connects) gets the same
command again without running the law twice, so observers and gains advance
exactly once per control period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dualarm_msgs_util.stamps import ns_to_s
from dualarm_sim.scenario import Reference

from .laws import ControlLaw


@dataclass(frozen=True)
class ControlOutput:
    stamp_ns: int
    torque_nm: np.ndarray
    signals: dict[str, np.ndarray]
    repeated: bool = False


class ControllerCore:
    """A law, its reference, and the bookkeeping of which state was answered."""

    def __init__(self, law: ControlLaw, reference: Reference) -> None:
        self.law = law
        self.reference = reference
        self.started = False
        self.last: ControlOutput | None = None
        self.failure_reported = False

    def on_state(self, q: np.ndarray, dq: np.ndarray, stamp_ns: int) -> ControlOutput:
        if self.last is not None and stamp_ns == self.last.stamp_ns:
            return ControlOutput(stamp_ns, self.last.torque_nm, self.last.signals, True)
        if not self.started:
            self.law.reset(q, dq)
            self.started = True
        q_d, dq_d, ddq_d = self.reference.evaluate(ns_to_s(stamp_ns))
        torque = self.law.compute(q, dq, q_d, dq_d, ddq_d)
        signals = {name: np.array(self.law.internals[name]) for name in self.law.internal_names}
        signals["q_d"] = q_d
        self.last = ControlOutput(stamp_ns, torque, signals)
        return self.last

    @property
    def failure(self) -> str | None:
        return self.law.failure
