"""At most one log line per reason per period, each line saying how many it stands for.

A flood of bad input (a hostile or broken publisher at kHz) must not become a flood
of log lines, and one reason must not hide another: rclpy's own throttle is per call
site, so the first bad command of one kind masks every other kind for a second and
the counts are lost. `ThrottledReasons` is pure (an injected clock, no middleware):
the node records every occurrence under a short, bounded reason key and logs the
lines it gets back, plus the pending counts `due()` hands out later, so a burst that
stops is still reported with its full count.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

#: One line per reason per this many seconds (what issue 11 asks: one per second).
DEFAULT_PERIOD_S = 1.0
#: Distinct reason keys kept; beyond this, new keys share OVERFLOW_KEY (the keys
#: should be a small fixed set; this bounds memory if a caller keys on input).
DEFAULT_MAX_REASONS = 64
OVERFLOW_KEY = "other reasons"
#: A message longer than this is cut (a command may name thousands of joints).
MAX_MESSAGE_CHARS = 300


@dataclass(frozen=True)
class Report:
    """One line to write: the latest message of a reason and how many it stands for."""

    key: str
    message: str
    severity: str
    count: int   # occurrences since this reason's previous line (this one included)
    total: int   # occurrences since the start

    @property
    def line(self) -> str:
        return f"{self.message} [{self.count} since the last report, {self.total} in total]"


@dataclass
class _Reason:
    message: str
    severity: str
    pending: int = 0
    total: int = 0
    last_line_s: float | None = None


class ThrottledReasons:
    """Counts occurrences per reason key; hands out at most one Report per key per period."""

    def __init__(self, period_s: float = DEFAULT_PERIOD_S,
                 clock: Callable[[], float] = time.monotonic,
                 max_reasons: int = DEFAULT_MAX_REASONS) -> None:
        if not period_s > 0.0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        if max_reasons < 1:
            raise ValueError(f"max_reasons must be >= 1, got {max_reasons}")
        self.period_s = float(period_s)
        self._clock = clock
        self._max_reasons = int(max_reasons)
        self._reasons: dict[str, _Reason] = {}

    def record(self, key: str, message: str, count: int = 1,
               severity: str = "warning") -> Report | None:
        """Count `count` occurrences of `key`; the Report to log now, or None (throttled).

        The first occurrence of a key is reported at once; later ones wait until a
        period has passed since that key's last line.
        """
        if key not in self._reasons and len(self._reasons) >= self._max_reasons:
            key = OVERFLOW_KEY
        reason = self._reasons.get(key)
        if reason is None:
            reason = self._reasons[key] = _Reason(message, severity)
        reason.message = message[:MAX_MESSAGE_CHARS]
        reason.severity = severity
        reason.pending += count
        reason.total += count
        now = self._clock()
        if reason.last_line_s is not None and now - reason.last_line_s < self.period_s:
            return None
        return self._report(key, reason, now)

    def due(self) -> list[Report]:
        """Reports for every key with unreported occurrences whose period has passed."""
        now = self._clock()
        return [self._report(key, reason, now) for key, reason in self._reasons.items()
                if reason.pending and (reason.last_line_s is None
                                       or now - reason.last_line_s >= self.period_s)]

    def total(self, key: str) -> int:
        """Occurrences of `key` so far (0 for a key never recorded)."""
        reason = self._reasons.get(key)
        return reason.total if reason else 0

    @staticmethod
    def _report(key: str, reason: _Reason, now: float) -> Report:
        report = Report(key, reason.message, reason.severity, reason.pending, reason.total)
        reason.pending = 0
        reason.last_line_s = now
        return report
