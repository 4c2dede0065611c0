"""
Timing statistics of a periodic loop over a sliding window. No ROS in here.

Like ros2cli's ``hz.py`` the computation is handed only times; the caller decides which clock
(monotonic wall time, or the node's ROS clock under ``use_sim_time``). Per cycle it records:
the scheduled start (None where a loop has no schedule, e.g. lockstep), the actual start, the
duration of the work, and how many cycles were skipped before it. ``summary()`` gives the achieved
rate, lateness (start - scheduled) and compute time (end - start) percentiles, period jitter
and missed cycles.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import threading

from ipc_lmi.errors import ConfigError
import numpy as np

DEFAULT_WINDOW = 2000  # cycles: 10 s at 200 Hz
PERCENTILES = (50.0, 99.0)
# Fraction of a period: keeps a start exactly on a deadline from rounding down to the previous.
_SLOT_ROUNDING = 1e-9


@dataclass(frozen=True)
class Spread:
    """p50, p99 and maximum (peak) of durations, in seconds (NaN when there is no data)."""

    p50: float
    p99: float
    peak: float

    @classmethod
    def of(cls, values: np.ndarray) -> Spread:
        """Return the spread of ``values`` (NaN for an empty array)."""
        if values.size == 0:
            return cls(math.nan, math.nan, math.nan)
        p50, p99 = np.percentile(values, PERCENTILES)
        return cls(float(p50), float(p99), float(np.max(values)))


@dataclass(frozen=True)
class LoopSummary:
    """What the diagnostics and the benchmark report about a loop."""

    cycles_total: int
    missed_total: int
    window_cycles: int
    window_missed: int
    rate_hz: float
    lateness: Spread
    compute: Spread
    period_jitter: Spread  # |interval between starts - nominal period|

    @property
    def missed_fraction(self) -> float:
        """Return missed / (done + missed) over the whole run."""
        planned = self.cycles_total + self.missed_total
        return self.missed_total / planned if planned else 0.0


class _Ring:
    """The last ``size`` values of a series in a preallocated array (no per-cycle allocation)."""

    def __init__(self, size: int, dtype: type = float) -> None:
        self._values: np.ndarray = np.zeros(size, dtype=dtype)
        self._count = 0

    def append(self, value: float) -> None:
        self._values[self._count % self._values.size] = value
        self._count += 1

    def ordered(self) -> np.ndarray:
        """Return a copy of the values held, oldest first."""
        size = self._values.size
        if self._count <= size:
            return self._values[:self._count].copy()
        split = self._count % size
        return np.concatenate((self._values[split:], self._values[:split]))


class LoopStats:
    """Record cycles of a loop with a nominal period and summarise the last ``window``."""

    def __init__(self, period_s: float, window: int = DEFAULT_WINDOW) -> None:
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ConfigError(f'loop period must be finite and > 0 s, got {period_s}')
        if window < 2:
            raise ConfigError(f'statistics window must hold at least 2 cycles, got {window}')
        self.period_s = period_s
        self._lock = threading.Lock()
        # Preallocated arrays, not deques of floats: the summary (once per diagnostics period)
        # then copies arrays instead of converting up to a window of Python floats four times,
        # which cost about 10 % of a cycle's CPU at a 60 s window (docs/controller.md).
        self._starts = _Ring(window)
        self._lateness = _Ring(window)
        self._compute = _Ring(window)
        self._missed = _Ring(window, dtype=np.int64)
        self.cycles_total = 0
        self.missed_total = 0

    def record(self, scheduled: float | None, started: float, compute_s: float,
               missed: int = 0) -> None:
        """
        Record one cycle and the cycles skipped before it.

        ``scheduled`` and ``started`` are on the loop's clock (seconds); ``compute_s`` is the
        work's duration measured on the monotonic clock (under sim time the loop clock stands
        still during a cycle).
        """
        with self._lock:
            self._starts.append(started)
            if scheduled is not None:
                self._lateness.append(started - scheduled)
            self._compute.append(compute_s)
            self._missed.append(missed)
            self.cycles_total += 1
            self.missed_total += missed

    def summary(self) -> LoopSummary:
        """Summarise the window (copied under the lock, computed outside it)."""
        with self._lock:
            starts = self._starts.ordered()
            lateness = self._lateness.ordered()
            compute = self._compute.ordered()
            window_missed = int(self._missed.ordered().sum())
            cycles_total, missed_total = self.cycles_total, self.missed_total
        rate = math.nan
        jitter = np.array([])
        if starts.size >= 2 and starts[-1] > starts[0]:
            rate = (starts.size - 1) / (starts[-1] - starts[0])
            jitter = np.abs(np.diff(starts) - self.period_s)
        return LoopSummary(cycles_total, missed_total, int(starts.size), window_missed, rate,
                           Spread.of(lateness), Spread.of(compute), Spread.of(jitter))


class DeadlineGrid:
    """
    Absolute deadlines ``t0 + n * period`` of a periodic loop, skipping those already missed.

    ``next_slot(now)`` is called when a cycle starts at ``now``. It returns the earliest
    deadline not yet served (the cycle's lateness is measured against it; negative if a timer
    fires early) and how many deadlines passed without a cycle: a cycle that starts after
    several deadlines serves the latest of them, the earlier ones count as missed, and the
    next deadline is the one after the latest.
    """

    def __init__(self, period_s: float, t0: float) -> None:
        self.period_s = period_s
        self._t0 = t0
        self._next_index = 0

    @property
    def next_deadline(self) -> float:
        """Return the earliest deadline not yet served."""
        return self._t0 + self._next_index * self.period_s

    def next_slot(self, now: float) -> tuple[float, int]:
        """Return (earliest unserved deadline, deadlines skipped) for a cycle at ``now``."""
        due = self.next_deadline
        latest = max(self._next_index,
                     math.floor((now - self._t0) / self.period_s + _SLOT_ROUNDING))
        skipped = latest - self._next_index
        self._next_index = latest + 1
        return due, skipped
