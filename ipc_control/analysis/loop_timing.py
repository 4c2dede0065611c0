"""
Timing of the control loop as the recorder saw it, from receive timestamps only.

Pure numpy. Definitions (``docs/metrics.md``):

- command rate: (number of commands - 1) / (last - first command receive time);
- intervals: differences of consecutive command receive times; a **long interval** is one
  longer than ``LONG_FACTOR`` times the median interval, and counts ``round(interval /
  mean) - 1`` **missed cycles** (periods in which no command arrived: the loop's timer
  missed them, or the recorder was late; the mean interval is the loop's period even when the
  recorder receives the commands in bursts, which makes the median far shorter). These are
  loop timing, never recording gaps (``gaps``: what a publisher sent and the bag lacks). The
  intervals of a latched controller (``latch``) are left out of the commands' figures, rate
  included. A lockstep loop has no timer: it runs at the plant's pace, misses no cycle, and
  its long intervals are only counted;
- state-to-command latency: for each command, its receive time minus the receive time of the
  newest joint_states received before it (the state it most likely answers). Both times come
  from the recorder's clock, so the recorder's own delivery delay mostly cancels; with
  ``use_sim_time`` the clock only moves with the plant and latencies read as zero.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

import numpy as np

LONG_FACTOR = 2.0
LARGEST_LONG = 5
PERCENTILES = (50.0, 90.0, 99.0)
MS_PER_S = 1000.0
DEFINITIONS = {
    'command_rate': '(commands - 1) / (last - first command receive time)',
    'long_interval': f'command interval longer than {LONG_FACTOR:g} x the median interval',
    'missed_cycles': 'sum over the long intervals of round(interval / mean interval) - 1: '
                     'loop periods without a command (receive times; not recording gaps)',
    'latency': 'command receive time - receive time of the newest joint_states '
               'received before it (recorder clock)',
}


@dataclass(frozen=True)
class Distribution:
    """Mean, extremes and percentiles (PERCENTILES) of a set of times, in ms; None if empty."""

    mean_ms: float | None = None
    min_ms: float | None = None
    max_ms: float | None = None
    p50_ms: float | None = None
    p90_ms: float | None = None
    p99_ms: float | None = None


@dataclass(frozen=True)
class LongInterval:
    """One of a stream's longest intervals: where it starts (s from the origin) and its length."""

    at_s: float
    length_ms: float


@dataclass(frozen=True)
class LongIntervals:
    """The intervals longer than ``LONG_FACTOR`` x the median and the cycles they missed."""

    count: int = 0
    threshold_ms: float | None = None
    total_s: float = 0.0
    missed_cycles: int = 0
    largest: tuple[LongInterval, ...] = ()


@dataclass(frozen=True)
class StreamTiming:
    """Rate, interval distribution and long intervals of one stream of receive times."""

    count: int
    rate_hz: float | None
    interval: Distribution
    long_intervals: LongIntervals
    # Intervals left out (across a latched controller's silence).
    skipped_intervals: int = 0


@dataclass(frozen=True)
class StateToCommand:
    """Latency from the newest state to each command, and unanswered or repeated states."""

    latency: Distribution
    commands_before_first_state: int
    commands_repeating_a_state: int
    states_without_command: int


@dataclass(frozen=True)
class LoopTiming:
    """A run's timing as the recorder saw it: commands, states, state-to-command latency."""

    commands: StreamTiming
    states: StreamTiming
    state_to_command: StateToCommand

    def to_dict(self) -> dict[str, Any]:
        """Return the report's JSON form, with the definitions."""
        return {**asdict(self), 'definitions': DEFINITIONS}


def _distribution_ms(values_s: np.ndarray) -> Distribution:
    if values_s.size == 0:
        return Distribution()
    ms = values_s * MS_PER_S
    p50, p90, p99 = (float(v) for v in np.percentile(ms, PERCENTILES))
    return Distribution(mean_ms=float(np.mean(ms)), min_ms=float(np.min(ms)),
                        max_ms=float(np.max(ms)), p50_ms=p50, p90_ms=p90, p99_ms=p99)


def kept_intervals(t: np.ndarray, skip: Sequence[int] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Return the intervals of ``t`` and their start indices, without those in ``skip``."""
    intervals = np.diff(np.asarray(t, dtype=float))
    keep = np.ones(intervals.size, dtype=bool)
    skip_idx = np.asarray([k for k in skip if 0 <= k < intervals.size], dtype=int)
    keep[skip_idx] = False
    return intervals[keep], np.flatnonzero(keep)


def stream_timing(t: np.ndarray, t_origin: float, skip: Sequence[int] = (),
                  timed: bool = True) -> StreamTiming:
    """
    Rate, interval distribution and long intervals of one stream of receive times (s).

    ``skip``: indices k of intervals t[k + 1] - t[k] to leave out (a deliberate silence);
    ``timed``: the stream comes from a timer (else no cycle can be missed).
    """
    t = np.asarray(t, dtype=float)
    intervals, starts = kept_intervals(t, skip)
    skipped = max(t.size - 1, 0) - intervals.size
    if intervals.size < 1:
        return StreamTiming(int(t.size), None, Distribution(), LongIntervals(), skipped)
    span = float(np.sum(intervals))
    median = float(np.median(intervals))
    threshold = LONG_FACTOR * median
    long_idx = np.flatnonzero(intervals > threshold)
    largest = long_idx[np.argsort(intervals[long_idx])[::-1][:LARGEST_LONG]]
    mean = span / intervals.size
    missed = (int(np.sum(np.maximum(np.rint(intervals[long_idx] / mean) - 1.0, 0.0)))
              if mean > 0.0 and timed else 0)
    long_intervals = LongIntervals(
        count=int(long_idx.size), threshold_ms=threshold * MS_PER_S,
        total_s=float(np.sum(intervals[long_idx])), missed_cycles=missed,
        largest=tuple(LongInterval(float(t[starts[i]] - t_origin),
                                   float(intervals[i] * MS_PER_S)) for i in largest))
    return StreamTiming(int(t.size), float(intervals.size / span) if span > 0 else None,
                        _distribution_ms(intervals), long_intervals, skipped)


def state_to_command(t_state: np.ndarray, t_command: np.ndarray) -> StateToCommand:
    """Latency from the newest state to each command, and unanswered or repeated states."""
    t_state = np.asarray(t_state, dtype=float)
    t_command = np.asarray(t_command, dtype=float)
    answered = np.searchsorted(t_state, t_command, side='right') - 1
    valid = answered >= 0
    latency = t_command[valid] - t_state[answered[valid]]
    idx = answered[valid]
    first = int(idx[0]) if idx.size else t_state.size
    states_after_start = t_state.size - first
    distinct = np.unique(idx).size
    return StateToCommand(
        latency=_distribution_ms(latency),
        commands_before_first_state=int(np.count_nonzero(~valid)),
        commands_repeating_a_state=int(idx.size - distinct),
        states_without_command=int(max(states_after_start - distinct, 0)))


def loop_timing(t_state_recv: np.ndarray, t_command_recv: np.ndarray,
                skip_commands: Sequence[int] = (), lockstep: bool = False) -> LoopTiming:
    """Report a run's timing: command stream, state stream, state-to-command latency."""
    origin = float(min(t_state_recv[0], t_command_recv[0]))
    return LoopTiming(commands=stream_timing(t_command_recv, origin, skip_commands,
                                             not lockstep),
                      states=stream_timing(t_state_recv, origin),
                      state_to_command=state_to_command(t_state_recv, t_command_recv))
