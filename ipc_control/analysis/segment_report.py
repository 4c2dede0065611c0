"""
One segment measured (``SegmentReport``), with the recording gaps and the latch in its window.

Pure (no ROS); the segments come from ``segments``. A segment lists the recording gaps in its
plant-time window (``gaps``, ``gap_note``: its metrics may be wrong there) and, when a latched
fault ended it, the latch (``latch_note``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
import math
from typing import Any, Sequence

from ipc_control.analysis import gaps as gap_check, latch, metrics
from ipc_control.analysis.segments import (
    command_states, increasing, MIN_SEGMENT_SAMPLES, Segment, silent_ranges)
from ipc_control.bag.reader import BagData, COMMAND_INFO, JOINT_STATES, MOTOR_VOLTAGE
import numpy as np

M_PER_MM = 1.0e-3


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
    latch_note: str | None = None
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
                    'note': self.note, 'latch_note': self.latch_note,
                    'metrics': self.metrics_dict(),
                    'spec_table': [asdict(row) for row in self.spec_table],
                    'verdict': self.verdict, 'not_excited_reason': self.not_excited_reason})
        return out


def analyse_segment(bag: BagData, segment: Segment, spec: metrics.Specification,
                    recording: gap_check.RecordingCheck | None = None) -> SegmentReport:
    """Metrics, specification table and verdict of one segment, with the gaps in its window."""
    js = bag.joint_states
    sl = slice(segment.i_start, segment.i_end)
    t_abs = js.t_stamp[sl]
    keep = increasing(t_abs)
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
        gap_note=gap_note(window) if window else None, note=note,
        latch_note=None if segment.latched is None else latch_text(
            segment.latched, js.t_stamp, 'control ended at the latch: '))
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


def latch_text(iv: latch.LatchedInterval, t_stamp: np.ndarray, prefix: str = '') -> str:
    """Return 'controller silent, fault latched at t1 s (cause), re-armed at t2 s'."""
    t0 = float(t_stamp[0])
    cause = f'{iv.fault}: {iv.reason}' if iv.reason else iv.fault
    rearm = ('not re-armed before the bag ends' if iv.i_rearm is None else
             f're-armed at {float(t_stamp[iv.i_rearm]) - t0:.3f} s')
    silent = (f'controller silent ({iv.silent_states} states without a command), '
              if iv.silent_states else 'controller commanding 0 V, ')
    return (f'{prefix}{silent}fault latched at {float(t_stamp[iv.i_latch]) - t0:.3f} s '
            f'({cause}), {rearm}')


def check_recording(bag: BagData, segments: Sequence[Segment],
                    latched: Sequence[latch.LatchedInterval] = ()) -> gap_check.RecordingCheck:
    """Check every recorded stream of the controlled part of the run for gaps."""
    js = bag.joint_states
    commands = command_states(bag)
    i_last = int(commands[-1])
    return gap_check.check_recording(
        js.t_stamp, commands, bag.command_info_stamps, bool(bag.lockstep),
        segments[0].i_start, i_last, tuple(bag.topic_names.get(key, key) for key in (
            JOINT_STATES, MOTOR_VOLTAGE, COMMAND_INFO)),
        silent_ranges(latched, js.t_stamp.size), bag.lockstep is False)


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
