"""Wall-clock deadlines for the realtime mode: each state leaves at its own instant.

A timer callback fires late by a varying amount and the plant step after it takes a
varying time, so publishing "when the step is done" puts both jitters on the period a
subscriber sees. The pacer instead fixes a deadline per period, `lead_s` after the
period's nominal instant: the step runs first (the timer fires at the nominal instant),
then the state waits for its deadline, sleeping most of the way and spinning on the
monotonic clock for the last `spin_s`. The offset between wall and sim time is then the
constant `lead_s`, and the period error is that of the wait alone.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

#: The default lead of a deadline after the period's nominal instant (s): room for the
#: timer's lateness plus one plant step on a busy 2-core machine.
DEFAULT_LEAD_S = 0.002
#: The default last stretch of a wait spent spinning rather than sleeping (s): more than
#: a sleep's usual overshoot on Linux (its 50 us timer slack plus wake-up latency).
DEFAULT_SPIN_S = 0.0003


@dataclass
class DeadlinePacer:
    """The realtime schedule on the monotonic clock (s): period k is owed from
    origin + k / rate_hz on, and its state is due at origin + t_sim + lead_s.

    `start(now_s, t_sim_s)` ties sim time t_sim_s to wall time now_s (again after a
    resynchronisation); `owed` says how many periods a tick must run, `deadline` when a
    state is due and `wait_until` holds the caller until then.
    """

    rate_hz: float
    lead_s: float = DEFAULT_LEAD_S
    spin_s: float = DEFAULT_SPIN_S
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    origin_s: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate_hz must be finite and > 0, got {self.rate_hz!r}")
        for name in ("lead_s", "spin_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0 s, got {value!r}")

    @property
    def started(self) -> bool:
        return self.origin_s is not None

    def start(self, now_s: float, t_sim_s: float) -> None:
        """(Re)anchor the schedule: sim time t_sim_s is wall time now_s."""
        self.origin_s = now_s - t_sim_s

    def owed(self, now_s: float, periods_done: int) -> int:
        """Periods due by now_s beyond the periods_done already run (the one in progress
        counts: a tick a little early or late still owes exactly one)."""
        return int(round((now_s - self._origin()) * self.rate_hz)) + 1 - periods_done

    def deadline(self, t_sim_s: float) -> float:
        """When the state of sim time t_sim_s is due (monotonic s)."""
        return self._origin() + t_sim_s + self.lead_s

    def wait_until(self, deadline_s: float) -> float:
        """Return at deadline_s, never before. Returns how late the call already was (s;
        0 when it had to wait)."""
        remaining = deadline_s - self.clock()
        if remaining <= 0.0:
            return -remaining
        if remaining > self.spin_s:
            self.sleep(remaining - self.spin_s)
        while self.clock() < deadline_s:
            pass
        return 0.0

    def _origin(self) -> float:
        if self.origin_s is None:
            raise RuntimeError("DeadlinePacer.start() was not called")
        return self.origin_s
