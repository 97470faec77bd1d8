"""The realtime schedule (dualarm_sim.pacing): deadlines fixed by the period count, never early."""

from __future__ import annotations

import time

import pytest

from dualarm_sim.pacing import DeadlinePacer


class FakeClock:
    """A monotonic clock the test moves: sleeping advances it by the requested time."""

    def __init__(self, now_s: float = 100.0) -> None:
        self.now_s = now_s
        self.slept: list[float] = []

    def __call__(self) -> float:
        self.now_s += 1e-6  # every read costs a microsecond, so a spin ends
        return self.now_s

    def sleep(self, duration_s: float) -> None:
        self.slept.append(duration_s)
        self.now_s += duration_s


def test_deadlines_follow_the_period_count_at_a_constant_lead():
    pacer = DeadlinePacer(rate_hz=100.0, lead_fraction=0.2)
    pacer.start(now_s=50.0, periods_done=100)
    # No drift: period k's deadline is exact, however late the ticks were.
    assert pacer.deadline(100) == pytest.approx(50.002)
    assert pacer.deadline(1100) == pytest.approx(60.002)


def test_owed_periods_count_the_one_in_progress_and_the_missed_ones():
    pacer = DeadlinePacer(rate_hz=100.0)
    pacer.start(now_s=10.0, periods_done=0)
    assert pacer.owed(10.0, periods_done=0) == 1
    assert pacer.owed(10.0104, periods_done=1) == 1   # a tick 0.4 ms late owes one
    assert pacer.owed(10.0096, periods_done=1) == 1   # and one 0.4 ms early too
    assert pacer.owed(10.05, periods_done=1) == 5     # four periods missed


def test_wait_sleeps_most_of_the_way_and_spins_the_rest():
    clock = FakeClock()
    pacer = DeadlinePacer(rate_hz=100.0, spin_s=0.0003, clock=clock,
                          sleep=clock.sleep)
    deadline = clock.now_s + 0.005
    assert pacer.wait_until(deadline) == 0.0
    assert clock.now_s >= deadline
    assert clock.slept == [pytest.approx(0.005 - 0.0003, abs=1e-5)]


def test_a_late_call_returns_at_once_and_says_how_late():
    clock = FakeClock()
    pacer = DeadlinePacer(rate_hz=100.0, clock=clock, sleep=clock.sleep)
    late = pacer.wait_until(clock.now_s - 0.003)
    assert late == pytest.approx(0.003, abs=1e-5)
    assert clock.slept == []


def test_the_real_clock_is_never_left_before_the_deadline():
    pacer = DeadlinePacer(rate_hz=100.0)
    for _ in range(20):
        deadline = time.monotonic() + 0.001
        pacer.wait_until(deadline)
        assert time.monotonic() >= deadline


@pytest.mark.parametrize("kwargs", [{"rate_hz": 0.0}, {"rate_hz": float("nan")},
                                    {"rate_hz": 100.0, "lead_fraction": -0.1},
                                    {"rate_hz": 100.0, "lead_fraction": 1.0},
                                    {"rate_hz": 100.0, "spin_s": float("inf")}])
def test_bad_settings_are_refused_by_name(kwargs):
    bad = next(k for k in ("spin_s", "lead_fraction", "rate_hz") if k in kwargs)
    with pytest.raises(ValueError, match=bad):
        DeadlinePacer(**kwargs)


def test_an_unstarted_schedule_says_so():
    with pytest.raises(RuntimeError, match="start"):
        DeadlinePacer(rate_hz=100.0).deadline(0)
