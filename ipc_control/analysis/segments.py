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

A segment that starts with a set-point change is a cart step, one that starts with a push a
disturbance rejection, any other a tilt recovery. Events on the same state make one segment;
its kind follows the first of: set-point change, push, gain change, hold end. The gain in use
at control start is the last gain received before the first command; if none came before,
the first gain message (the controller's gain file is not in the bag). Every segment lists
the recording gaps in its window (``gaps``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
import math
from typing import Any, Sequence

from ipc_control.analysis import gaps as gap_check, metrics
from ipc_control.bag.reader import (
    BagData, COMMAND_INFO, JOINT_STATES, MOTOR_VOLTAGE, Series, X_REF_EVERY_COMMAND)
from ipc_lmi.contract import COMMAND_INFO_GAIN_VERSION, COMMAND_INFO_STAMP, COMMAND_INFO_X_REF
from ipc_lmi.errors import BagError
import numpy as np

CAUSE_START = 'control start'
CAUSE_GAIN = 'gain change'
CAUSE_X_REF = 'x_ref change'
CAUSE_DISTURBANCE = 'disturbance'
CAUSE_RESET = 'hold end'
# When events fall on the same state, the first cause here names the segment.
CAUSE_PRIORITY = (CAUSE_X_REF, CAUSE_DISTURBANCE, CAUSE_GAIN, CAUSE_RESET, CAUSE_START)
KIND_OF_CAUSE = {CAUSE_X_REF: 'cart_step', CAUSE_DISTURBANCE: 'disturbance'}
GAIN_RTOL = 1.0e-9
# A gain message and the first command with its version are this many states apart at most
# (2 s at 200 Hz: far beyond any delivery delay, far below the time between two retunes).
GAIN_MATCH_STATES = 400
X_REF_TOL_M = 1.0e-9
M_PER_MM = 1.0e-3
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


def find_segments(bag: BagData, x_ref_default: float = 0.0) -> list[Segment]:
    """Split the controlled part of the run at gain and set-point changes, pushes and holds."""
    t_start = float(bag.voltage.t_recv[0])
    answered = command_states(bag)
    i_command = int(answered[0])
    i_start = hold_end(bag, i_command)
    gain0, x_ref, events, hold_starts = _events(bag, t_start, i_start, x_ref_default)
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
    segments = []
    for n, bound in enumerate(bounds):
        end = bounds[n + 1].i_state if n + 1 < len(bounds) else max(i_last, bound.i_state + 1)
        # A hold (a reset) inside the segment ends it: the held stretch is no response.
        cut = [a for a in hold_starts if bound.i_state < a < end]
        end = min(cut) if cut else end
        segments.append(Segment(
            n, bound.cause, bound.i_state, end, bound.gain, bound.x_ref, bound.x_ref_before,
            max(i_command - i_start, 0) if n == 0 else 0,
            bound.push if bound.cause == CAUSE_DISTURBANCE else None))
    return segments


def _increasing(t: np.ndarray) -> np.ndarray:
    """Mask keeping samples whose time is later than every earlier kept sample."""
    keep = np.ones(t.size, dtype=bool)
    keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep


@dataclass(frozen=True)
class SegmentReport:
    """The analysis of one segment: where it lies, its metrics, specification rows, verdict."""

    index: int
    cause: str
    kind: str
    t_start_s: float
    duration_s: float
    samples: int
    gain: tuple[float, ...] | None
    x_ref_m: float
    x_ref_before_m: float
    unrecorded_commands: int
    push_force_n: float | None
    gaps: tuple[gap_check.Gap, ...] = ()
    gap_note: str | None = None
    note: str | None = None
    response: metrics.Response | None = None
    effort: metrics.ControlEffort | None = None
    final: metrics.FinalErrors | None = None
    spec_table: tuple[metrics.SpecRow, ...] = ()
    verdict: str = 'not measurable'
    not_excited_reason: str | None = None

    def metrics_dict(self) -> dict[str, Any] | None:
        """Return the response, effort and final errors as the report's one ``metrics`` table."""
        if self.response is None or self.effort is None or self.final is None:
            return None
        return {**self.response.to_dict(), **asdict(self.effort), **asdict(self.final)}

    def to_dict(self) -> dict[str, Any]:
        """Return the segment as the report's JSON holds it."""
        out = {name: getattr(self, name) for name in (
            'index', 'cause', 'kind', 't_start_s', 'duration_s', 'samples', 'gain', 'x_ref_m',
            'x_ref_before_m', 'unrecorded_commands', 'push_force_n')}
        out['gain'] = list(self.gain) if self.gain is not None else None
        out.update({'gaps': [asdict(gap) for gap in self.gaps], 'gap_note': self.gap_note,
                    'note': self.note, 'metrics': self.metrics_dict(),
                    'spec_table': [asdict(row) for row in self.spec_table],
                    'verdict': self.verdict, 'not_excited_reason': self.not_excited_reason})
        return out


def analyse_segment(bag: BagData, segment: Segment, spec: metrics.Specification,
                    recording: gap_check.RecordingCheck | None = None) -> SegmentReport:
    """Metrics, specification table and verdict of one segment, with the gaps in its window."""
    js = bag.joint_states
    sl = slice(segment.i_start, segment.i_end)
    t_abs = js.t_stamp[sl]
    keep = _increasing(t_abs)
    t = t_abs[keep] - t_abs[0]
    x, theta = js.x[sl][keep], js.theta[sl][keep]
    t_start = float(js.t_stamp[segment.i_start] - js.t_stamp[0])
    duration = float(t[-1]) if t.size else 0.0
    window = recording.in_window(t_start, t_start + duration) if recording is not None else ()
    note = None
    if segment.unrecorded_commands:
        note = (f'the first {segment.unrecorded_commands} commands are not in the bag '
                '(the recorder matched the controller late): the segment starts at the '
                "end of the plant's hold; peak |V| and energy omit those commands")
    where = SegmentReport(
        index=segment.index, cause=segment.cause, kind=segment.kind, t_start_s=t_start,
        duration_s=duration, samples=int(t.size), gain=segment.gain, x_ref_m=segment.x_ref,
        x_ref_before_m=segment.x_ref_before, unrecorded_commands=segment.unrecorded_commands,
        push_force_n=segment.push_force, gaps=tuple(window),
        gap_note=gap_note(window) if window else None, note=note)
    if t.size < MIN_SEGMENT_SAMPLES or not np.all(np.isfinite(np.concatenate([x, theta]))):
        return replace(where, note='fewer than two states or non-finite values')
    response: metrics.Response
    if segment.kind == 'cart_step':
        response = metrics.cart_step(t, x, theta, segment.x_ref)
    elif segment.kind == 'disturbance':
        response = metrics.disturbance_rejection(t, x, theta, segment.x_ref, segment.push_force)
    else:
        response = metrics.tilt_recovery(t, x, theta, segment.x_ref)
    cmd_state = command_states(bag)
    in_seg = (cmd_state >= segment.i_start) & (cmd_state < segment.i_end)
    t_cmd = js.t_stamp[cmd_state[in_seg]] - t_abs[0]
    table = tuple(metrics.specification_table(response, spec))
    return replace(
        where, response=response,
        effort=metrics.control_effort(t_cmd, bag.voltage.values[in_seg], float(t[-1])),
        final=metrics.final_errors(t, x, theta, segment.x_ref), spec_table=table,
        verdict=verdict(table), not_excited_reason=not_excited_reason(response))


def gap_note(window: Sequence[gap_check.Gap]) -> str:
    """Say which recording gaps lie in a segment's window (its metrics may be wrong)."""
    parts = [f'{g.stream} {g.missing} missing ({g.duration_s:.3f} s from {g.start_s:.3f} s)'
             for g in window]
    return ('the recording has gaps in this window, so its metrics may be wrong: '
            + '; '.join(parts))


def check_recording(bag: BagData, segments: Sequence[Segment]) -> gap_check.RecordingCheck:
    """Check every recorded stream of the controlled part of the run for gaps."""
    js = bag.joint_states
    commands = command_states(bag)
    i_last = int(commands[-1])
    return gap_check.check_recording(
        js.t_stamp, commands, bag.command_info_stamps, bool(bag.lockstep),
        segments[0].i_start, i_last, tuple(bag.topic_names.get(key, key) for key in (
            JOINT_STATES, MOTOR_VOLTAGE, COMMAND_INFO)))


def not_excited_reason(response: metrics.Response) -> str | None:
    """Say why a response has nothing to judge (None when it was excited)."""
    if response.excited:
        return None
    if isinstance(response, metrics.CartStep):
        return (f'|x_ref - x0| = {abs(response.step_m) / M_PER_MM:.2f} mm < '
                f'{metrics.MIN_CART_STEP_M / M_PER_MM:g} mm: no set-point step')
    if isinstance(response, metrics.DisturbanceRejection):
        return (f'theta moved at most {response.max_theta_change_deg:.3f} deg from its value '
                f'at the push (< {math.degrees(metrics.MIN_PUSH_TILT_RAD):g} deg)')
    return (f'|theta0| = {abs(response.initial_theta_deg):.3f} deg < '
            f'{math.degrees(metrics.MIN_TILT_STEP_RAD):g} deg: no tilt to recover from')


def verdict(table: Sequence[metrics.SpecRow]) -> str:
    """Summarise a specification table; rows that do not apply are named."""
    results = {row.result for row in table}
    if results == {'n/a'}:
        return 'not excited'
    if 'fail' in results:
        return 'fails: ' + ', '.join(r.metric for r in table if r.result == 'fail')
    skipped = [r.metric for r in table if r.result == 'n/a']
    return 'meets the specification' + (f' ({", ".join(skipped)}: n/a)' if skipped else '')
