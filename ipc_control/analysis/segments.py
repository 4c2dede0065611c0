"""
A recorded run split into responses, each measured (``SegmentReport``).

Segments start at a gain or set-point change, a push or a reset;
``ipc_control.analysis.report`` assembles the run's report from them.

Pure (no ROS); works on ``bag.reader.BagData``.

Time base: responses are measured in the plant's time, the joint_states header stamps (sim
time). Every response starts when the robot starts to move under control, from what the bag
holds (docs/metrics.md, "Time base and segments"):

- control start: the end of the plant's hold. A held plant (``wait_for_command``) publishes
  its initial state bit for bit unchanged, so the hold is a run of identical states and ends
  at its last state, whatever commands came (and were ignored) before; with no hold in the
  bag, the state the first recorded command answered.
- a reset: the plant holds again; the segment before ends where the hold starts, a new one
  (cause ``hold end``) starts where it ends.
- a set-point change: at the state answered by the first command carrying the new x_ref
  (``~/command_info``; else /diagnostics key ``x_ref``, only as timely as its period).
- a gain change: at the state answered by the first command with the new gain version
  (``~/command_info``: exact); without it, at the state answered by the first command
  recorded after the gain message (the controller swaps the gain between two commands).
- a push (``disturbance``, non-zero ``force.x``): at the state the plant reports it acted
  after (its /diagnostics keys ``last_push_after_stamp_ns`` and ``last_push_force_n``: exact,
  whenever the recorder received the push). Without those reports, from the receive order: in
  lockstep at the state answered by the first command recorded after it (the plant takes its
  inbox with that answer and pushes from that state on); otherwise at the newest state
  received before it (the plant takes it at the next period boundary).
- a latched fault (the controller's /diagnostics, ``latch``): the segment ends at the latching
  state; a new one (cause ``re-arm``) starts at the re-armed loop's first answered state
  (named ``hold end`` when the plant's post-reset hold ends there, as it usually does). Events
  while latched start no segment.
- a segment of fewer than two states is merged into the segment right after it, or dropped
  when none follows at once (a latch, a hold or the bag's end comes next); the run's report
  lists each (``segment_notes``).

A segment that starts with a set-point change is a cart step, one that starts with a push a
disturbance rejection, any other a tilt recovery. Events on the same state make one segment;
its kind follows the first of: set-point change, push, gain change, hold end. The gain in use
at control start is the last gain received before the first command; if none came before,
the first gain message (the controller's gain file is not in the bag). Each segment is
measured by ``segment_report``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Sequence

from ipc_control.analysis import latch
from ipc_control.bag.reader import BagData, Series, X_REF_EVERY_COMMAND
from ipc_lmi.contract import COMMAND_INFO_GAIN_VERSION, COMMAND_INFO_STAMP, COMMAND_INFO_X_REF
from ipc_lmi.errors import BagError
import numpy as np

CAUSE_START = 'control start'
CAUSE_GAIN = 'gain change'
CAUSE_X_REF = 'x_ref change'
CAUSE_DISTURBANCE = 'disturbance'
CAUSE_RESET = 'hold end'
CAUSE_REARM = 're-arm'
# When events fall on the same state, the first cause here names the segment.
CAUSE_PRIORITY = (CAUSE_X_REF, CAUSE_DISTURBANCE, CAUSE_GAIN, CAUSE_RESET, CAUSE_REARM,
                  CAUSE_START)
KIND_OF_CAUSE = {CAUSE_X_REF: 'cart_step', CAUSE_DISTURBANCE: 'disturbance'}
GAIN_RTOL = 1.0e-9
# A gain message and the first command with its version are this many states apart at most
# (2 s at 200 Hz: far beyond any delivery delay, far below the time between two retunes).
GAIN_MATCH_STATES = 400
X_REF_TOL_M = 1.0e-9
# A command_info state stamp (float s) matches the joint_states stamp this close.
STAMP_MATCH_S = 1.0e-7
# A segment needs this many states to be measured at all.
MIN_SEGMENT_SAMPLES = 2


@dataclass(frozen=True)
class Segment:
    """One response: joint_states indices [i_start, i_end), its cause, gain and set-point."""

    index: int
    cause: str
    i_start: int
    i_end: int
    gain: tuple[float, ...] | None
    x_ref: float
    x_ref_before: float
    # States between the true start and the first recorded command (a late DDS match).
    unrecorded_commands: int = 0
    # force.x (N) of the push that starts a disturbance segment.
    push_force: float | None = None
    # The latched fault that ends the segment (control ended at its latching state).
    latched: latch.LatchedInterval | None = None

    @property
    def kind(self) -> str:
        return KIND_OF_CAUSE.get(self.cause, 'tilt_recovery')


def state_index(t_state_recv: np.ndarray, t_event_recv: np.ndarray | float) -> np.ndarray:
    """Index of the newest state received at or before each event (clipped to 0)."""
    idx = np.searchsorted(t_state_recv, t_event_recv, side='right') - 1
    return np.maximum(idx, 0)


def command_states(bag: BagData) -> np.ndarray:
    """
    Return the index of the state each motor_voltage command answered.

    Exact when ``~/command_info`` was recorded with every command (one record per command, in
    the same order, carrying the stamp of the state answered); else by receive order, the
    newest state received before the command (exact to within one state).
    """
    js = bag.joint_states
    stamps = bag.command_info_stamps
    if stamps is None or stamps.size != bag.voltage.t_recv.size:
        return state_index(js.t_recv, bag.voltage.t_recv)
    # A stamp whose state the bag lost maps to the newest recorded state before it.
    idx = np.searchsorted(js.t_stamp, stamps + STAMP_MATCH_S, side='right') - 1
    return np.maximum(idx, 0)


def answered_index(bag: BagData, t_event_recv: np.ndarray | float) -> np.ndarray:
    """
    Index of the state answered by the first command received after each event.

    What the event acts on when the loop takes it with the next command: a gain swap, and in
    lockstep a push (the plant takes its inbox with the answer to the state it published).
    After the last command: the last state.
    """
    js, commands = bag.joint_states, bag.voltage.t_recv
    answered = command_states(bag)
    j = np.searchsorted(commands, t_event_recv, side='right')
    last = js.t_stamp.size - 1
    return np.where(j < commands.size, answered[np.minimum(j, commands.size - 1)], last)


def _changes(series: Series | None, t_start: float, same: Any,
             initial: Any) -> tuple[Any, list[tuple[float, Any]]]:
    """Return the value in use at t_start and the later (time, value) changes."""
    if series is None or series.t_recv.size == 0:
        return initial, []
    before = np.flatnonzero(series.t_recv <= t_start)
    in_use = series.values[before[-1]] if before.size else series.values[0]
    current, changes = in_use, []
    for t, value in zip(series.t_recv, series.values):
        if t > t_start and not same(value, current):
            changes.append((float(t), value))
            current = value
    return in_use, changes


def _pushes(bag: BagData, t_start: float) -> list[tuple[float, str, float]]:
    """Pushes (receive time, cause, force) after control start; a zero force is no push."""
    series = bag.disturbance
    if series is None:
        return []
    return [(float(t), CAUSE_DISTURBANCE, float(f)) for t, f in zip(series.t_recv, series.values)
            if t > t_start and f != 0.0]


def held_runs(bag: BagData) -> list[tuple[int, int]]:
    """
    Return the runs [a, b] (indices, b > a) of bit-identical consecutive states: the holds.

    A held plant (``wait_for_command``, at start and after a reset) publishes its initial
    state unchanged; a moving robot never repeats a state exactly. The hold ends at ``b``: the
    plant applies the first command it takes from there on.
    """
    js = bag.joint_states
    states = np.column_stack([js.x, js.xdot, js.theta, js.thetadot])
    same = np.concatenate([[False], np.all(states[1:] == states[:-1], axis=1), [False]])
    edges = np.diff(same.astype(np.int8))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return [(int(a), int(b)) for a, b in zip(starts, ends)]


def hold_end(bag: BagData, i_command: int) -> int:
    """
    Return the state at which control starts: the end of the plant's hold around the start.

    The response starts when the robot is released, not at the first command: a plant that
    holds until enough subscribers listen ignores the first commands, and a recorder that
    matched the controller late misses them. The start is the end of the last hold that
    begins at or before the first recorded command's state ``i_command``; with no hold there
    (a plant that never held, or a bag that starts after the hold), ``i_command``.
    """
    before = [b for a, b in held_runs(bag) if a <= i_command]
    return before[-1] if before else i_command


@dataclass(frozen=True)
class _Event:
    """An event placed on the state it acts on."""

    i_state: int
    cause: str
    value: Any


def _events(bag: BagData, t_start: float, i_start: int,
            x_ref_default: float) -> tuple[Any, float, list[_Event], list[int]]:
    """Gain in use, x_ref in use, the later events by state, and the starts of later holds."""
    js = bag.joint_states
    gain0, gain_changes = _changes(
        bag.gain, t_start, lambda a, b: np.allclose(a, b, rtol=GAIN_RTOL, atol=0.0), None)
    x_ref0, x_ref_changes = _changes(
        bag.x_ref, t_start, lambda a, b: abs(float(a) - float(b)) <= X_REF_TOL_M,
        x_ref_default)
    changes = _version_changes(bag)
    events = [_Event(_nearest(changes, int(answered_index(bag, t))), CAUSE_GAIN, k)
              for t, k in gain_changes]
    if _exact_x_ref(bag):
        events += _x_ref_events(bag, i_start)
    else:
        events += [_Event(int(state_index(js.t_recv, t)), CAUSE_X_REF, float(v))
                   for t, v in x_ref_changes]
    if bag.pushes_taken:
        # Exact: the plant reported the stamp of the state each push acts after.
        events += [_Event(int(np.searchsorted(js.t_stamp, stamp + STAMP_MATCH_S, side='right')
                              - 1), CAUSE_DISTURBANCE, force)
                   for stamp, force in bag.pushes_taken if force != 0.0]
    else:
        place = answered_index if bag.lockstep else (
            lambda b, t: state_index(b.joint_states.t_recv, t))
        events += [_Event(int(place(bag, t)), cause, f) for t, cause, f in _pushes(bag, t_start)]
    holds = [(a, b) for a, b in held_runs(bag) if a > i_start]
    events += [_Event(b, CAUSE_RESET, None) for _, b in holds]
    events.sort(key=lambda e: e.i_state)
    return gain0, float(x_ref0), events, [a for a, _ in holds]


def _version_changes(bag: BagData) -> np.ndarray:
    """States answered by the first command of each new gain version (command_info)."""
    rows = bag.command_records
    if rows is None or rows.shape[0] < 2:
        return np.zeros(0, dtype=int)
    versions = rows[:, COMMAND_INFO_GAIN_VERSION]
    first = np.flatnonzero(versions[1:] != versions[:-1]) + 1
    stamps = rows[first, COMMAND_INFO_STAMP]
    return np.searchsorted(bag.joint_states.t_stamp, stamps + STAMP_MATCH_S, side='right') - 1


def _nearest(changes: np.ndarray, i_state: int) -> int:
    """
    Move a gain change placed by receive order onto the nearest new gain version, if close.

    The gain message can reach the recorder later than the commands that already use it (a
    lost sample resent by the next heartbeat); the commands' own gain versions say exactly
    where the controller swapped.
    """
    if changes.size == 0:
        return i_state
    j = int(changes[np.argmin(np.abs(changes - i_state))])
    return j if abs(j - i_state) <= GAIN_MATCH_STATES else i_state


def _exact_x_ref(bag: BagData) -> bool:
    """Tell whether the set-point comes with every command (command_info)."""
    return bag.command_info is not None and bag.command_info.shape[0] > 0 and (
        bag.x_ref_source.endswith(X_REF_EVERY_COMMAND))


def _x_ref_events(bag: BagData, i_start: int) -> list[_Event]:
    """Set-point changes at the state answered by the first command carrying the new value."""
    rows = bag.command_records
    if rows is None:  # _exact_x_ref: the set-point comes with every command record
        raise BagError('no command_info records to take the set-point from')
    stamps, x_ref = rows[:, COMMAND_INFO_STAMP], rows[:, COMMAND_INFO_X_REF]
    idx = np.maximum(np.searchsorted(bag.joint_states.t_stamp, stamps + STAMP_MATCH_S,
                                     side='right') - 1, 0)
    before = np.flatnonzero(idx <= i_start)
    current = x_ref[before[-1]] if before.size else x_ref[0]
    events = []
    for i, value in zip(idx, x_ref):
        if i > i_start and abs(value - current) > X_REF_TOL_M:
            events.append(_Event(int(i), CAUSE_X_REF, float(value)))
            current = value
    return events


@dataclass
class _Bound:
    """Where a segment starts, and what holds from there on."""

    i_state: int
    cause: str
    gain: tuple[float, ...] | None
    x_ref: float
    x_ref_before: float
    push: float | None


@dataclass(frozen=True)
class Split:
    """The run's segments, the latched intervals, and the short segments merged or dropped."""

    segments: tuple[Segment, ...]
    latched: tuple[latch.LatchedInterval, ...]
    notes: tuple[str, ...]


def latched_intervals(bag: BagData) -> list[latch.LatchedInterval]:
    """Return the latched faults the controller's reports prove (``latch.find_latched``)."""
    return latch.find_latched(bag.controller_reports, bag.voltage.t_recv, bag.voltage.values,
                              command_states(bag), bag.joint_states.t_stamp.size)


def silent_ranges(latched: Sequence[latch.LatchedInterval],
                  n_states: int) -> list[tuple[int, int]]:
    """State ranges [a, b) after each latch and before the re-armed loop's first state."""
    return [(iv.i_latch + 1, n_states if iv.i_rearm is None else iv.i_rearm)
            for iv in latched]


def find_segments(bag: BagData, x_ref_default: float = 0.0) -> list[Segment]:
    """Split the controlled part of the run at gain and set-point changes, pushes and holds."""
    return list(split_run(bag, x_ref_default).segments)


def split_run(bag: BagData, x_ref_default: float = 0.0) -> Split:
    """Segments of the run, cut at latched faults, with short ones merged or dropped."""
    t_start = float(bag.voltage.t_recv[0])
    answered = command_states(bag)
    i_command = int(answered[0])
    i_start = hold_end(bag, i_command)
    gain0, x_ref, events, hold_starts = _events(bag, t_start, i_start, x_ref_default)
    latched = latched_intervals(bag)
    events += [_Event(iv.i_rearm, CAUSE_REARM, None) for iv in latched
               if iv.i_rearm is not None and iv.i_rearm > i_start]
    events.sort(key=lambda e: e.i_state)
    gain = None if gain0 is None else tuple(float(k) for k in gain0)
    bounds = [_Bound(i_start, CAUSE_START, gain, x_ref, x_ref, None)]
    for event in events:
        if event.i_state < i_start:
            continue
        before, push = x_ref, None
        if event.cause == CAUSE_GAIN:
            gain = tuple(float(k) for k in event.value)
        elif event.cause == CAUSE_X_REF:
            x_ref = event.value
        elif event.cause == CAUSE_DISTURBANCE:
            push = event.value
        if any(iv.contains(event.i_state) for iv in latched):
            continue  # no control while latched: the change holds from the re-arm on
        cause = event.cause
        if event.i_state == bounds[-1].i_state:
            # Events on the same state: one segment, named by the cause of highest priority.
            prev = bounds.pop()
            cause = min(cause, prev.cause, key=CAUSE_PRIORITY.index)
            before = prev.x_ref_before
            push = prev.push if push is None else push
        bounds.append(_Bound(event.i_state, cause, gain, x_ref, before, push))
    # Control ends with the last command: the state it answered is the last one measured.
    i_last = int(answered[-1]) + 1
    # A hold (a reset) inside a segment ends it, and so does a latch (after its state).
    cuts = sorted([(a, None) for a in hold_starts] + [(iv.i_latch + 1, iv) for iv in latched],
                  key=lambda c: c[0])
    segments = []
    for n, bound in enumerate(bounds):
        end = bounds[n + 1].i_state if n + 1 < len(bounds) else max(i_last, bound.i_state + 1)
        cut = [c for c in cuts if bound.i_state < c[0] < end or (
            c[1] is not None and bound.i_state < c[0] <= end)]
        end, ended_by = (cut[0][0], cut[0][1]) if cut else (end, None)
        segments.append(Segment(
            n, bound.cause, bound.i_state, end, bound.gain, bound.x_ref, bound.x_ref_before,
            max(i_command - i_start, 0) if n == 0 else 0,
            bound.push if bound.cause == CAUSE_DISTURBANCE else None, ended_by))
    kept, notes = _merge_short(bag, segments)
    return Split(tuple(kept), tuple(latched), tuple(notes))


def _measurable(bag: BagData, seg: Segment) -> int:
    """Return the states of a segment whose stamps increase (what its metrics use)."""
    return int(np.count_nonzero(increasing(bag.joint_states.t_stamp[seg.i_start:seg.i_end])))


def _merge_short(bag: BagData, segments: list[Segment]) -> tuple[list[Segment], list[str]]:
    """
    Merge a segment of fewer than MIN_SEGMENT_SAMPLES states into the next, or drop it.

    Merged when the next segment starts where it ends (it takes the earlier start and the
    cause of higher priority); dropped when a latch, a hold or the bag's end follows.
    """
    t0 = float(bag.joint_states.t_stamp[0])
    kept: list[Segment] = []
    notes: list[str] = []
    pending: Segment | None = None
    for n, seg in enumerate(segments):
        if pending is not None:
            seg = replace(seg, i_start=pending.i_start, x_ref_before=pending.x_ref_before,
                          cause=min(seg.cause, pending.cause, key=CAUSE_PRIORITY.index),
                          unrecorded_commands=pending.unrecorded_commands,
                          push_force=seg.push_force if seg.push_force is not None
                          else pending.push_force)
            pending = None
        if _measurable(bag, seg) >= MIN_SEGMENT_SAMPLES:
            kept.append(seg)
            continue
        states = seg.i_end - seg.i_start
        where = (f'{seg.cause} at {bag.joint_states.t_stamp[seg.i_start] - t0:.3f} s '
                 f'({states} state{"s" if states != 1 else ""})')
        following = segments[n + 1] if n + 1 < len(segments) else None
        if following is not None and following.i_start == seg.i_end:
            pending = seg
            notes.append(f'{where}: merged into the {following.cause} segment right after it')
        else:
            why = ('the fault latched' if seg.latched is not None else
                   'the bag ends' if following is None else 'a hold follows')
            notes.append(f'{where}: dropped, too short to measure ({why})')
    if not kept:  # nothing measurable: keep the run's first segment, reported as such
        kept, notes = segments[:1], []
    return [replace(seg, index=index, push_force=seg.push_force
                    if seg.cause == CAUSE_DISTURBANCE else None)
            for index, seg in enumerate(kept)], notes


def increasing(t: np.ndarray) -> np.ndarray:
    """Mask keeping samples whose time is later than every earlier kept sample."""
    keep = np.ones(t.size, dtype=bool)
    keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep
