"""Wall-clock deadlines for the realtime mode: each state leaves at its own instant.

A timer callback fires late by a varying amount and the plant step after it takes a
varying time, so publishing "when the step is done" puts both jitters on the period a
subscriber sees. The pacer instead fixes a deadline per period: period k begins at
origin + k / rate_hz (the timer's nominal tick), its step runs at once, and the state
it steps to is due `lead_fraction` of a period later. The wait sleeps most of the way
and spins on the monotonic clock for the last `spin_s`. Wall and sim time then keep a
constant offset, and the period error is that of the wait alone.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

#: Where in its period a state is due, as a fraction of the period: room for the timer's
#: lateness plus one plant step on a busy 2-core machine (2 ms at 100 Hz), leaving the
#: controller the rest of the period to answer before the next step.
DEFAULT_LEAD_FRACTION = 0.2
#: The last stretch of a wait spent spinning rather than sleeping (s): more than a
#: sleep's usual overshoot on Linux (its 50 us timer slack plus wake-up latency).
DEFAULT_SPIN_S = 0.0003


@dataclass
class DeadlinePacer:
    """The realtime schedule on the monotonic clock (s): period k (0, 1, ...) is owed
    from origin + k / rate_hz on, and the state it steps to is due lead_fraction of a
    period later.

    `start(now_s, periods_done)` makes now_s the beginning of period periods_done (again
    after a resynchronisation); `owed` says how many periods a tick must run,
    `deadline(k)` when period k's state is due and `wait_until` holds the caller until
    then.
    """

    rate_hz: float
    lead_fraction: float = DEFAULT_LEAD_FRACTION
    spin_s: float = DEFAULT_SPIN_S
    clock: Callable[[], float] = time.monotonic
    sleep: Callable[[float], None] = time.sleep
    origin_s: float | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0.0):
            raise ValueError(f"rate_hz must be finite and > 0, got {self.rate_hz!r}")
        if not 0.0 <= self.lead_fraction < 1.0:
            raise ValueError(f"lead_fraction must be in [0, 1), got {self.lead_fraction!r}")
        if not (math.isfinite(self.spin_s) and self.spin_s >= 0.0):
            raise ValueError(f"spin_s must be finite and >= 0 s, got {self.spin_s!r}")

    @property
    def started(self) -> bool:
        return self.origin_s is not None

    def start(self, now_s: float, periods_done: int) -> None:
        """(Re)anchor the schedule: period periods_done begins at now_s."""
        self.origin_s = now_s - periods_done / self.rate_hz

    def owed(self, now_s: float, periods_done: int) -> int:
        """Periods due by now_s beyond the periods_done already run (the one in progress
        counts: a tick a little early or late still owes exactly one)."""
        return int(round((now_s - self._origin()) * self.rate_hz)) + 1 - periods_done

    def deadline(self, period: int) -> float:
        """When the state that period `period` steps to is due (monotonic s)."""
        return self._origin() + (period + self.lead_fraction) / self.rate_hz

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
