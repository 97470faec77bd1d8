"""ThrottledReasons with an injected clock: one line per reason per period, with counts."""

from __future__ import annotations

import pytest

from dualarm_msgs_util.log_throttle import (
    MAX_MESSAGE_CHARS,
    OVERFLOW_KEY,
    ThrottledReasons,
)


class FakeClock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


@pytest.fixture()
def clock() -> FakeClock:
    return FakeClock()


def test_a_flood_of_one_reason_gives_one_line_per_period_with_its_counts(clock):
    throttle = ThrottledReasons(1.0, clock)
    lines = []
    for i in range(10_000):             # 10 kHz for 1 s
        clock.now_s = 100.0 + i * 1e-4
        report = throttle.record("nan", f"non-finite effort #{i}")
        if report:
            lines.append(report)
    assert [(r.count, r.total) for r in lines] == [(1, 1)]
    assert throttle.due() == []         # its period has not passed yet
    clock.now_s = 101.0
    (later,) = throttle.due()
    assert (later.count, later.total) == (9_999, 10_000)
    assert later.message == "non-finite effort #9999"  # the latest detail
    assert "9999 since the last report, 10000 in total" in later.line
    assert throttle.due() == []         # nothing pending any more
    clock.now_s = 102.5
    report = throttle.record("nan", "again")
    assert (report.count, report.total) == (1, 10_001)


def test_one_reason_never_masks_another(clock):
    throttle = ThrottledReasons(1.0, clock)
    first = [throttle.record(key, key) for key in ("stale", "future", "nan")]
    assert [r.key for r in first] == ["stale", "future", "nan"]
    assert throttle.record("stale", "stale") is None
    assert throttle.record("unknown", "unknown").key == "unknown"  # a new reason: at once
    clock.now_s += 1.0
    assert [(r.key, r.count) for r in throttle.due()] == [("stale", 1)]
    assert throttle.total("stale") == 2 and throttle.total("never") == 0


def test_counts_can_be_recorded_in_bulk_and_severity_is_kept(clock):
    throttle = ThrottledReasons(1.0, clock)
    assert throttle.record("overrun", "12 periods late", count=12).count == 12
    assert throttle.record("overrun", "3 periods late", count=3) is None
    clock.now_s += 2.0
    report = throttle.record("back", "commands are back", severity="info")
    assert report.severity == "info"
    (overrun,) = throttle.due()
    assert (overrun.count, overrun.total, overrun.severity) == (3, 15, "warning")


def test_keys_and_messages_are_bounded(clock):
    throttle = ThrottledReasons(1.0, clock, max_reasons=3)
    reports = [throttle.record(f"key{i}", "x" * 10_000) for i in range(100)]
    assert [r.key for r in reports if r] == ["key0", "key1", "key2", OVERFLOW_KEY]
    assert throttle.total(OVERFLOW_KEY) == 97
    assert len(reports[0].message) == MAX_MESSAGE_CHARS


@pytest.mark.parametrize("period_s, max_reasons", [(0.0, 5), (-1.0, 5), (1.0, 0)])
def test_bad_settings_are_refused(period_s, max_reasons):
    with pytest.raises(ValueError):
        ThrottledReasons(period_s, max_reasons=max_reasons)
