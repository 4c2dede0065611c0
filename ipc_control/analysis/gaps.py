"""
What a recording lost: gaps in the recorded streams, found from the plant's own stamps.

Pure numpy. Definitions (``docs/metrics.md``, "Gaps"). A gap is only what a publisher sent
and the bag lacks: a latched controller's silence (``latch``) and the cycles a timer loop
missed (reported by the controller itself) are not gaps.

- The plant stamps every state on a fixed grid, one publish period apart (sim time). A
  **state gap** is a step between consecutive ``joint_states`` stamps longer than
  ``1 + GRID_TOLERANCE`` periods; it misses ``round(step / period) - 1`` states, and its
  duration is that many periods.
- Commands answer states. ``motor_voltage`` is paired with the newest state recorded before
  it (receive order, exact to within one state: in a fast lockstep run a command and the next
  state arrive within microseconds and their arrival stamps can swap), so a **command gap** is
  a run of more than one consecutive controlled state that no recorded command answers. With
  ``~/command_info`` recorded, one record per command: equal counts pair them exactly, a
  count that differs is a gap of the difference over the controlled window (after a backlog,
  receive order cannot say where).
  ``~/command_info`` carries the stamp of the state each command answered, so its gaps are
  found on the plant's grid like the states': any missing stamp in lockstep (every state is
  answered exactly once), more than one in a row on a timer (a controller on its own timer
  can land two commands on one state and none on the next).
- States inside a latched interval (``silent``: the controller reported a latched fault and
  sent nothing) are expected to be unanswered: no command or command_info gap lies there.
- A loop on its own timer (the controller's /diagnostics say so: ``timer``) answers the newest
  state it has when it runs: it skips states when it misses cycles or the plant publishes in
  a burst, so a run of unanswered states proves nothing was sent. Its runs are
  ``unanswered_runs`` (loop timing), not gaps; what proves a loss there is one record per
  command: a command_info count that differs from the command count. A bag that does not say
  the loop mode (an older run) keeps the grid rules above.
- Gaps are in plant time counted from the first state of the bag, like every other time of
  the report; a gap from ``start_s`` to ``end_s`` lies between the last sample before it and
  the first after it. States that ``~/command_info`` says were answered before the first
  recorded state are a gap at the start (negative times).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

# A stamp step up to 1.5 periods is on the grid (the plant's stamps are exact nanoseconds).
GRID_TOLERANCE = 0.5
# Consecutive unanswered states a loop may leave: none in lockstep, one on a timer.
ALLOWED_UNANSWERED = {True: 0, False: 1}
# Pairing commands with states by receive order is exact to within one state.
RECEIVE_ORDER_SLACK = 1


@dataclass(frozen=True)
class Gap:
    """Samples missing from one stream between two recorded ones (plant time, s)."""

    stream: str
    start_s: float
    end_s: float
    missing: int
    duration_s: float

    def overlaps(self, t0: float, t1: float) -> bool:
        """Tell whether the gap lies (partly) inside the plant-time window [t0, t1]."""
        return self.start_s < t1 and self.end_s > t0


@dataclass(frozen=True)
class StreamCheck:
    """The gap check of one stream: what was expected, what is there, what is missing."""

    stream: str
    checked: bool
    samples: int
    missing: int
    gaps: tuple[Gap, ...]
    rule: str

    @property
    def missing_s(self) -> float:
        """Total plant time of the stream's gaps (s)."""
        return float(sum(gap.duration_s for gap in self.gaps))


@dataclass(frozen=True)
class RecordingCheck:
    """Every stream's check; ``lossless`` when no checked stream has a gap."""

    period_s: float | None
    lockstep: bool
    streams: tuple[StreamCheck, ...]
    # A timer loop's runs of unanswered states: skipped by the loop, not lost (no gap).
    unanswered_runs: tuple[Gap, ...] = ()

    @property
    def gaps(self) -> tuple[Gap, ...]:
        """Every gap of every stream, by start time."""
        return tuple(sorted((g for s in self.streams for g in s.gaps), key=lambda g: g.start_s))

    @property
    def lossless(self) -> bool:
        """Tell whether no checked stream lost anything."""
        return not self.gaps

    def in_window(self, t0: float, t1: float) -> tuple[Gap, ...]:
        """Return the gaps that lie (partly) inside the plant-time window [t0, t1]."""
        return tuple(g for g in self.gaps if g.overlaps(t0, t1))


def grid_period(stamps: np.ndarray) -> float | None:
    """Return the plant's publish period: the most common step between stamps (s)."""
    steps = np.diff(np.asarray(stamps, dtype=float))
    steps = steps[steps > 0.0]
    return float(np.median(steps)) if steps.size else None


def grid_gaps(stream: str, stamps: np.ndarray, period: float, origin: float) -> list[Gap]:
    """Gaps of a stream of plant stamps (s) on a grid of ``period``."""
    stamps = np.asarray(stamps, dtype=float)
    steps = np.diff(stamps)
    gaps = []
    for i in np.flatnonzero(steps > (1.0 + GRID_TOLERANCE) * period):
        missing = int(np.rint(steps[i] / period)) - 1
        gaps.append(Gap(stream, float(stamps[i] - origin), float(stamps[i + 1] - origin),
                        missing, missing * period))
    return gaps


def unanswered_runs(answered: np.ndarray, i_first: int, i_last: int, allowed: int,
                    silent: Sequence[tuple[int, int]] = ()) -> list[tuple[int, int]]:
    """
    Return (first, last) state indices of each run of unanswered states.

    A run is more than ``allowed`` states in [i_first, i_last] that no command answers.

    ``answered`` holds the index of the state each command answers; states in a ``silent``
    range [a, b) (a latched controller) need no answer.
    """
    if i_last <= i_first:
        return []
    covered = np.zeros(i_last - i_first + 1, dtype=bool)
    inside = answered[(answered >= i_first) & (answered <= i_last)]
    covered[inside - i_first] = True
    for a, b in silent:
        covered[max(a - i_first, 0):max(b - i_first, 0)] = True
    # Starts and ends of the runs of uncovered states (indices into covered).
    edges = np.diff(np.concatenate([[0], (~covered).astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(i_first + int(start), i_first + int(end) - 1) for start, end in zip(starts, ends)
            if end - start > allowed]


def run_gap(stream: str, run: tuple[int, int], t_stamp: np.ndarray, i_first: int,
            i_last: int, period: float, origin: float) -> Gap:
    """Return the gap of an unanswered run: from the last state before it to the first after."""
    first, last = run
    before, after = max(first - 1, i_first), min(last + 1, i_last)
    missing = last - first + 1
    return Gap(stream, float(t_stamp[before] - origin), float(t_stamp[after] - origin),
               missing, missing * period)


def unanswered_gaps(stream: str, answered: np.ndarray, t_stamp: np.ndarray, i_first: int,
                    i_last: int, allowed: int, period: float, origin: float,
                    silent: Sequence[tuple[int, int]] = ()) -> list[Gap]:
    """Return the gaps of the runs of ``unanswered_runs``."""
    return [run_gap(stream, run, t_stamp, i_first, i_last, period, origin)
            for run in unanswered_runs(answered, i_first, i_last, allowed, silent)]


def _states_before_the_first(stream: str, info_stamps: np.ndarray, period: float,
                             origin: float) -> list[Gap]:
    """States that commands answered before the first recorded state: lost at the start."""
    earlier = np.unique(info_stamps[info_stamps < origin - GRID_TOLERANCE * period])
    if not earlier.size:
        return []
    missing = int(np.rint((origin - earlier[0]) / period))
    return [Gap(stream, float(earlier[0] - origin), 0.0, missing, missing * period)]


def _in_silence(gap: Gap, windows: Sequence[tuple[float, float]]) -> bool:
    """Tell whether every sample a gap misses lies inside one latched window (plant time)."""
    return any(a <= gap.start_s and gap.end_s <= b for a, b in windows)


def check_recording(t_stamp: np.ndarray, command_states: np.ndarray,
                    info_stamps: np.ndarray | None, lockstep: bool, i_first: int,
                    i_last: int, names: Sequence[str],
                    silent: Sequence[tuple[int, int]] = (),
                    timer: bool = False) -> RecordingCheck:
    """
    Check the state stream, the commands and (if recorded) command_info for gaps.

    ``command_states``: index of the state each motor_voltage answers (receive order);
    ``info_stamps``: the state stamps command_info carries, or None when it is not in the bag;
    [i_first, i_last]: the controlled states; ``names``: the three streams' names;
    ``silent``: state ranges [a, b) a latched controller left unanswered on purpose;
    ``timer``: the loop is known to run on its own timer (its unanswered runs are no gaps).
    """
    t_stamp = np.asarray(t_stamp, dtype=float)
    period = grid_period(t_stamp)
    state_name, command_name, info_name = names
    if period is None:
        unchecked = f'fewer than two distinct stamps: {state_name} cannot be checked'
        return RecordingCheck(None, lockstep, (
            StreamCheck(state_name, False, int(t_stamp.size), 0, (), unchecked),))
    origin = float(t_stamp[0])
    allowed = ALLOWED_UNANSWERED[lockstep]
    state_gaps = grid_gaps(state_name, t_stamp, period, origin)
    if info_stamps is not None and np.size(info_stamps):
        state_gaps = _states_before_the_first(state_name, np.asarray(info_stamps, dtype=float),
                                              period, origin) + state_gaps
    streams = [StreamCheck(
        state_name, True, int(t_stamp.size), sum(g.missing for g in state_gaps),
        tuple(state_gaps), f'stamps on a grid of {period * 1e3:g} ms')]
    slack = max(allowed, RECEIVE_ORDER_SLACK)
    count = int(np.size(command_states))
    records = (int(np.size(info_stamps))
               if info_stamps is not None and np.size(info_stamps) else None)
    unanswered: list[Gap] = []
    last = t_stamp.size - 1
    windows = [(float(t_stamp[max(a - 1, 0)] - origin), float(t_stamp[min(b, last)] - origin))
               for a, b in silent]
    if records is not None and records != count:
        # One record per command: a count that differs means commands (or records) were lost;
        # where is unknown, since receive order cannot pair them after a backlog.
        lost = abs(records - count)
        command_gaps = [Gap(command_name, float(t_stamp[i_first] - origin),
                            float(t_stamp[i_last] - origin), lost, lost * period)]
        rule = f'one command per command_info record ({count} commands, {records} records)'
    else:
        spans = unanswered_runs(np.asarray(command_states), i_first, i_last, slack, silent)
        command_gaps = [run_gap(command_name, run, t_stamp, i_first, i_last, period, origin)
                        for run in spans]
        rule = (f'answers the recorded states (at most {slack} in a row unanswered; paired '
                'through command_info when it has one record per command; none expected '
                'while the controller reported a latched fault)')
        if timer and not lockstep:
            unanswered, command_gaps = command_gaps, []
            rule = (f'one command per command_info record ({count} commands, {records} '
                    'records); a timer loop answers the newest state: its unanswered states '
                    'are loop timing' if records is not None else
                    'nothing to check: a timer loop answers the newest state it has, and '
                    'without command_info no record says what it sent')
    streams.append(StreamCheck(command_name, True, count, sum(g.missing for g in command_gaps),
                               tuple(command_gaps), rule))
    if info_stamps is not None and np.size(info_stamps) and timer and not lockstep:
        streams.append(StreamCheck(
            info_name, True, int(np.size(info_stamps)), 0, (), 'one record per command (the '
            'count check above); a timer loop answers the newest state, so its stamps are '
            'not on the grid'))
    elif info_stamps is not None and np.size(info_stamps):
        stamps = np.unique(np.asarray(info_stamps, dtype=float))
        run = allowed * period
        # The controlled window only, as for the commands (a held plant ignores commands).
        t_first = float(t_stamp[i_first] - origin)
        info_gaps = [g for g in grid_gaps(info_name, stamps, period, origin)
                     if g.duration_s > run + GRID_TOLERANCE * period and g.end_s > t_first
                     and not _in_silence(g, windows)]
        streams.append(StreamCheck(
            info_name, True, int(np.size(info_stamps)), sum(g.missing for g in info_gaps),
            tuple(info_gaps), f'state stamps on the grid (at most {allowed} in a row '
            'missing; none expected while the controller reported a latched fault)'))
    return RecordingCheck(period, lockstep, tuple(streams), tuple(unanswered))
