"""Loop timing statistics, the deadline grid and the loop thread with an injected clock."""
from __future__ import annotations

import math

from ipc_control.loop.periodic import Between, PeriodicLoop
from ipc_control.loop.stats import DeadlineGrid, LoopStats
import numpy as np
import pytest

PERIOD = 0.005


def test_summary_of_a_perfect_loop() -> None:
    stats = LoopStats(PERIOD, window=100)
    for k in range(100):
        t = k * PERIOD
        stats.record(t, t, 20e-6)
    summary = stats.summary()
    assert summary.rate_hz == pytest.approx(200.0)
    assert summary.lateness.peak == 0.0
    assert summary.compute.p50 == pytest.approx(20e-6)
    assert summary.period_jitter.peak == pytest.approx(0.0, abs=1e-12)
    assert (summary.cycles_total, summary.missed_total, summary.missed_fraction) == (100, 0, 0.0)


def test_percentiles_and_window() -> None:
    stats = LoopStats(PERIOD, window=100)
    rng = np.random.default_rng(1)
    lateness = rng.uniform(0.0, 1e-3, 300)
    for k, late in enumerate(lateness):
        stats.record(k * PERIOD, k * PERIOD + late, 1e-5, missed=1 if k == 10 else 0)
    summary = stats.summary()
    window = lateness[-100:]
    assert summary.window_cycles == 100 and summary.cycles_total == 300
    assert summary.lateness.p50 == pytest.approx(np.percentile(window, 50))
    assert summary.lateness.p99 == pytest.approx(np.percentile(window, 99))
    assert summary.lateness.peak == pytest.approx(window.max())
    assert summary.missed_total == 1 and summary.window_missed == 0
    assert summary.missed_fraction == pytest.approx(1 / 301)


def test_empty_and_unscheduled_summaries_are_nan() -> None:
    stats = LoopStats(PERIOD)
    assert math.isnan(stats.summary().rate_hz)
    stats.record(None, 0.0, 1e-5)
    stats.record(None, 0.01, 1e-5)
    summary = stats.summary()
    assert math.isnan(summary.lateness.p50) and summary.rate_hz == pytest.approx(100.0)


def test_bad_period_or_window_is_refused() -> None:
    with pytest.raises(ValueError, match='period'):
        LoopStats(0.0)
    with pytest.raises(ValueError, match='window'):
        LoopStats(PERIOD, window=1)


def test_grid_serves_latest_deadline_and_counts_skipped() -> None:
    grid = DeadlineGrid(PERIOD, t0=1.0)
    assert grid.next_slot(1.0) == (1.0, 0)
    assert grid.next_deadline == pytest.approx(1.005)
    assert grid.next_slot(1.0052) == (pytest.approx(1.005), 0)
    # Woke 2.4 periods after the due deadline 1.010: the cycle is 12 ms late, serves the
    # deadline 1.020, and the two before it (1.010, 1.015) count as missed.
    due, skipped = grid.next_slot(1.010 + 2.4 * PERIOD)
    assert due == pytest.approx(1.010) and skipped == 2
    assert grid.next_deadline == pytest.approx(1.025)
    # A timer firing a little early serves the next deadline with negative lateness.
    assert grid.next_slot(1.0249) == (pytest.approx(1.025), 0)


class FakeClock:
    """A clock that advances only when the loop sleeps (plus a fixed cost per step)."""

    def __init__(self) -> None:
        self.now = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.now += seconds


def test_periodic_loop_sleeps_to_absolute_deadlines_and_skips_missed() -> None:
    clock = FakeClock()
    stats = LoopStats(PERIOD)
    starts: list[float] = []

    def step(now: float) -> None:
        starts.append(now)
        # Cycle 3 overruns by 2.5 periods; the others cost 1 ms.
        clock.now += 2.5 * PERIOD if len(starts) == 3 else 1e-3

    PeriodicLoop(PERIOD, step, stats, clock=clock, sleep=clock.sleep).run_cycles(6)
    offsets = np.array(starts) - starts[0]
    # Deadlines 0, 1, 2 on time; cycle 3 overruns to 4.5 periods: deadline 3 is missed, the
    # next cycle starts 1.5 periods late and serves deadline 4; then 5 and 6 on time.
    assert offsets[:3] == pytest.approx([0.0, PERIOD, 2 * PERIOD])
    assert offsets[3] == pytest.approx(4.5 * PERIOD)
    assert offsets[4:] == pytest.approx([5 * PERIOD, 6 * PERIOD])
    summary = stats.summary()
    assert summary.missed_total == 1
    assert summary.lateness.peak == pytest.approx(1.5 * PERIOD)
    assert summary.compute.peak == pytest.approx(2.5 * PERIOD)


def test_the_loop_wakes_between_cycles_only_when_something_falls_due_before_its_deadline(
        ) -> None:
    clock = FakeClock()
    stats = LoopStats(PERIOD)
    starts: list[float] = []
    between: list[float] = []
    due: list[float | None] = [None]

    def step(now: float) -> None:
        starts.append(now)
        if len(starts) == 2:
            due[0] = now + 0.4 * PERIOD   # falls due before the next deadline

    def run_between(now: float) -> None:
        between.append(now)
        due[0] = now + 3 * PERIOD if len(between) == 1 else None   # after the next deadline

    loop = PeriodicLoop(PERIOD, step, stats, clock=clock, sleep=clock.sleep,
                        between=Between(lambda: due[0], run_between))
    loop.run_cycles(6)
    offsets = np.array(starts) - starts[0]
    assert offsets == pytest.approx(np.arange(6) * PERIOD)   # the deadlines never move
    assert len(between) == 2
    assert between[0] - starts[0] == pytest.approx(1.4 * PERIOD)
    assert between[1] - starts[0] == pytest.approx(4.4 * PERIOD)
    assert stats.summary().missed_total == 0 and stats.cycles_total == 6


def test_a_between_step_that_does_not_move_its_time_waits_for_the_cycle() -> None:
    clock = FakeClock()
    calls: list[float] = []
    loop = PeriodicLoop(PERIOD, lambda now: None, LoopStats(PERIOD), clock=clock,
                        sleep=clock.sleep, between=Between(lambda: 0.0, calls.append))
    loop.run_cycles(3)   # due at 0.0 for ever: once per cycle, never a busy loop
    assert len(calls) == 3
