"""
Offline analysis of a recorded run: segments per gain or set-point change, metrics, report.

Pure (no ROS); works on ``bag_reader.BagData``.

Time base: responses are measured in the plant's time, the joint_states header stamps (sim
time). Events that only have a receive time (commands, gain messages, set-point changes seen
in /diagnostics) are placed at the newest joint_states received before them, i.e. at the
state they act on.

Segments: the first starts at the first motor_voltage command (control starts; before it a
plant with wait_for_command just holds its initial state), moved back to the end of that hold
when the recorder missed the first commands (``hold_end``); the last ends at the state the
last command answered (after it nobody controls the plant). A new segment starts at every
gain message whose K differs from the gain in use, and at every change of the cart
set-point ``x_ref`` (from the controller's ~/command_info when recorded, which carries it with
every command; else from /diagnostics key ``x_ref``, which is only as timely as its period),
and at every push on the plant's ``disturbance`` topic (non-zero ``force.x``) received after
control start. A push is placed, like every event, at the newest state received before it:
the plant applies it from the next physics period on, so that state is normally the last
one before the push (exact to within one state: docs/metrics.md). A segment that starts
with a set-point change is a cart step, one that starts with a push a disturbance rejection,
any other a tilt recovery. Events on the same state make one
segment; its kind follows the first of: set-point change, push, gain change.
The gain in use at control start is the last gain received before it; if none came before,
the first gain message is taken as the gain in use (the controller's gain file is not in the
bag).
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Sequence

from ipc_control.analysis import loop_timing, metrics
from ipc_control.bag.reader import BagData, Series
import numpy as np

CAUSE_START = 'control start'
CAUSE_GAIN = 'gain change'
CAUSE_X_REF = 'x_ref change'
CAUSE_DISTURBANCE = 'disturbance'
# When events fall on the same state, the first cause here names the segment.
CAUSE_PRIORITY = (CAUSE_X_REF, CAUSE_DISTURBANCE, CAUSE_GAIN, CAUSE_START)
KIND_OF_CAUSE = {CAUSE_X_REF: 'cart_step', CAUSE_DISTURBANCE: 'disturbance'}
GAIN_RTOL = 1.0e-9
X_REF_TOL_M = 1.0e-9
M_PER_MM = 1.0e-3
# A segment needs this many states to be measured at all.
MIN_SEGMENT_SAMPLES = 2
# The recorder's custom_data key naming its receive clock, and how a sim-time clock reads.
RECEIVE_CLOCK_KEY = 'receive_clock'
SIM_TIME_PREFIX = 'sim time'
SIM_TIME_TIMING_NOTE = (
    'the receive timestamps are sim time (recorder with use_sim_time): they advance in '
    "steps of the plant's /clock, so the command intervals, gaps and latencies are artefacts "
    'of that clock, not the loop timing (record with wall time, the default, to measure it)')
# A sim-time recorder stamps joint_states k with /clock k-1 or k: a spread of its receive
# time minus the stamp beyond this many state periods means it fell behind (a backlog).
SKEW_PERIODS = 2.0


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


def hold_end(bag: BagData, i_command: int) -> int:
    """
    Move the control start back to the end of the plant's hold, if the first commands are lost.

    A recorder that matched the controller's publisher late misses its first commands; the
    plant (wait_for_command) held its initial state until the real first command. If the
    states just before the first recorded command already move, the start is the last state
    that equals its predecessor (the last held one); otherwise ``i_command`` is kept.
    """
    js = bag.joint_states
    if i_command == 0:
        return 0
    states = np.column_stack([js.x, js.xdot, js.theta, js.thetadot])[:i_command + 1]
    same = np.all(states[1:] == states[:-1], axis=1)
    if same[-1]:
        return i_command
    held = np.flatnonzero(same)
    return int(held[-1]) + 1 if held.size else i_command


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


def find_segments(bag: BagData, x_ref_default: float = 0.0) -> list[Segment]:
    """Split the controlled part of the run at gain changes, set-point changes and pushes."""
    js = bag.joint_states
    t_start = float(bag.voltage.t_recv[0])
    gain0, gain_changes = _changes(
        bag.gain, t_start, lambda a, b: np.allclose(a, b, rtol=GAIN_RTOL, atol=0.0), None)
    x_ref0, x_ref_changes = _changes(
        bag.x_ref, t_start, lambda a, b: abs(float(a) - float(b)) <= X_REF_TOL_M,
        x_ref_default)
    events = sorted([(t, CAUSE_GAIN, k) for t, k in gain_changes]
                    + [(t, CAUSE_X_REF, float(v)) for t, v in x_ref_changes]
                    + _pushes(bag, t_start),
                    key=lambda e: e[0])
    gain = None if gain0 is None else tuple(float(k) for k in gain0)
    x_ref = float(x_ref0)
    i_command = int(state_index(js.t_recv, t_start))
    i_start = hold_end(bag, i_command)
    bounds = [(i_start, CAUSE_START, gain, x_ref, x_ref, None)]
    for t, cause, value in events:
        before, push = x_ref, None
        if cause == CAUSE_GAIN:
            gain = tuple(float(k) for k in value)
        elif cause == CAUSE_X_REF:
            x_ref = value
        else:
            push = value
        i = int(state_index(js.t_recv, t))
        if i == bounds[-1][0]:
            # Events on the same state: one segment, named by the cause of highest priority.
            prev = bounds.pop()
            cause = min(cause, prev[1], key=CAUSE_PRIORITY.index)
            before = prev[4]
            push = prev[5] if push is None else push
        bounds.append((i, cause, gain, x_ref, before, push))
    # Control ends with the last command: the state it answered is the last one measured.
    i_last = int(state_index(js.t_recv, float(bag.voltage.t_recv[-1]))) + 1
    segments = []
    for n, (i, cause, k, ref, before, push) in enumerate(bounds):
        end = bounds[n + 1][0] if n + 1 < len(bounds) else max(i_last, i + 1)
        segments.append(Segment(n, cause, i, end, k, ref, before,
                                i_command - i_start if n == 0 else 0,
                                push if cause == CAUSE_DISTURBANCE else None))
    return segments


def _increasing(t: np.ndarray) -> np.ndarray:
    """Mask keeping samples whose time is later than every earlier kept sample."""
    keep = np.ones(t.size, dtype=bool)
    keep[1:] = t[1:] > np.maximum.accumulate(t)[:-1]
    return keep


def analyse_segment(bag: BagData, segment: Segment,
                    spec: metrics.Specification) -> dict[str, Any]:
    """Metrics, specification table and verdict of one segment."""
    js = bag.joint_states
    sl = slice(segment.i_start, segment.i_end)
    t_abs = js.t_stamp[sl]
    keep = _increasing(t_abs)
    t = t_abs[keep] - t_abs[0]
    x, theta = js.x[sl][keep], js.theta[sl][keep]
    out: dict[str, Any] = {
        'index': segment.index, 'cause': segment.cause, 'kind': segment.kind,
        't_start_s': float(js.t_stamp[segment.i_start] - js.t_stamp[0]),
        'duration_s': float(t[-1]) if t.size else 0.0, 'samples': int(t.size),
        'gain': list(segment.gain) if segment.gain is not None else None,
        'x_ref_m': segment.x_ref, 'x_ref_before_m': segment.x_ref_before,
        'unrecorded_commands': segment.unrecorded_commands,
        'push_force_n': segment.push_force,
    }
    if segment.unrecorded_commands:
        out['note'] = (f'the first {segment.unrecorded_commands} commands are not in the bag '
                       '(the recorder matched the controller late): the segment starts at the '
                       "end of the plant's hold; peak |V| and energy omit those commands")
    if t.size < MIN_SEGMENT_SAMPLES or not np.all(np.isfinite(np.concatenate([x, theta]))):
        out.update({'metrics': None, 'spec_table': [], 'verdict': 'not measurable',
                    'note': 'fewer than two states or non-finite values'})
        return out
    if segment.kind == 'cart_step':
        response = metrics.cart_step(t, x, theta, segment.x_ref)
    elif segment.kind == 'disturbance':
        response = metrics.disturbance_rejection(t, x, theta, segment.x_ref, segment.push_force)
    else:
        response = metrics.tilt_recovery(t, x, theta, segment.x_ref)
    cmd_state = state_index(js.t_recv, bag.voltage.t_recv)
    in_seg = (cmd_state >= segment.i_start) & (cmd_state < segment.i_end)
    t_cmd = js.t_stamp[cmd_state[in_seg]] - t_abs[0]
    response.update(metrics.control_effort(t_cmd, bag.voltage.values[in_seg], float(t[-1])))
    response.update(metrics.final_errors(t, x, theta, segment.x_ref))
    table = metrics.specification_table(response, spec)
    out.update({'metrics': response, 'spec_table': table, 'verdict': verdict(table),
                'not_excited_reason': not_excited_reason(response)})
    return out


def not_excited_reason(response: dict[str, Any]) -> str | None:
    """Say why a response has nothing to judge (None when it was excited)."""
    if response['excited']:
        return None
    if response['kind'] == 'cart_step':
        return (f'|x_ref - x0| = {abs(response["step_m"]) / M_PER_MM:.2f} mm < '
                f'{metrics.MIN_CART_STEP_M / M_PER_MM:g} mm: no set-point step')
    if response['kind'] == 'disturbance':
        return (f'theta moved at most {response["max_theta_change_deg"]:.3f} deg from its value '
                f'at the push (< {math.degrees(metrics.MIN_PUSH_TILT_RAD):g} deg)')
    return (f'|theta0| = {abs(response["initial_theta_deg"]):.3f} deg < '
            f'{math.degrees(metrics.MIN_TILT_STEP_RAD):g} deg: no tilt to recover from')


def _sim_time_clock(bag: BagData) -> bool:
    return (bag.custom_data.get(RECEIVE_CLOCK_KEY) or '').startswith(SIM_TIME_PREFIX)


def timing_note(bag: BagData) -> str | None:
    """Warn when the receive timestamps cannot measure loop timing (a sim-time recorder)."""
    return SIM_TIME_TIMING_NOTE if _sim_time_clock(bag) else None


def event_placement(bag: BagData) -> dict[str, Any]:
    """
    How exactly events (gain and set-point changes, pushes) are placed on the states.

    Events only have receive times. With wall-clock arrival stamps (the recorder's default)
    their order against the states is the order of arrival: exact to within one state. A
    sim-time recorder stamps in its callback with the last /clock it processed; when its
    queues back up, joint_states k is stamped with a much later /clock than k's own, and an
    event can be placed seconds away from the state it acted on. The spread of (receive time
    - header stamp) over the joint_states measures that (0 to one period when it kept up).
    """
    js = bag.joint_states
    if not _sim_time_clock(bag) or js.t_stamp.size < MIN_SEGMENT_SAMPLES:
        return {'uncertainty_s': None, 'note': None}
    skew = js.t_recv + bag.recv_origin_ns / 1.0e9 - js.t_stamp
    spread = float(np.max(skew) - np.min(skew))
    period = float(np.median(np.diff(js.t_stamp)))
    if spread <= SKEW_PERIODS * period:
        return {'uncertainty_s': spread, 'note': None}
    return {'uncertainty_s': spread, 'note': (
        f'the sim-time recorder fell behind: its receive times ran from {np.min(skew):+.3f} s '
        f'to {np.max(skew):+.3f} s off the state stamps, so gain changes, set-point changes '
        f'and pushes may be placed up to {spread:.2f} s away from the state they acted on and '
        'the segment boundaries are unreliable; record with wall time (the default)')}


def verdict(table: Sequence[dict[str, Any]]) -> str:
    """Summarise a specification table; rows that do not apply are named."""
    results = {row['result'] for row in table}
    if results == {'n/a'}:
        return 'not excited'
    if 'fail' in results:
        return 'fails: ' + ', '.join(r['metric'] for r in table if r['result'] == 'fail')
    skipped = [r['metric'] for r in table if r['result'] == 'n/a']
    return 'meets the specification' + (f' ({", ".join(skipped)}: n/a)' if skipped else '')


def analyse(bag: BagData, spec: metrics.Specification = metrics.Specification(),
            x_ref_default: float = 0.0) -> dict[str, Any]:
    """Build the machine-readable report of a run."""
    js = bag.joint_states
    segments = find_segments(bag, x_ref_default)
    return {
        'bag': {
            'path': str(bag.path), 'storage': bag.storage, 'ros_distro': bag.ros_distro,
            'custom_data': bag.custom_data, 'topics': bag.topics,
            'topic_names': bag.topic_names,
            'duration_s': float(js.t_stamp[-1] - js.t_stamp[0]),
            'dropped_messages': bag.dropped,
        },
        'specification': {'settling_time_s': spec.settling_time_s,
                          'overshoot_deg': spec.overshoot_deg, 'rise_time_s': spec.rise_time_s},
        'definitions': DEFINITIONS,
        'x_ref_source': (bag.x_ref_source if bag.x_ref is not None
                         else f'not in the bag; assumed {x_ref_default:g} m'),
        'x_ref_default_m': x_ref_default,
        'control_start_s': float(js.t_stamp[segments[0].i_start] - js.t_stamp[0]),
        'segments': [analyse_segment(bag, s, spec) for s in segments],
        'loop_timing': loop_timing.loop_timing(js.t_recv, bag.voltage.t_recv),
        'receive_clock': bag.custom_data.get(RECEIVE_CLOCK_KEY),
        'timing_note': timing_note(bag),
        'event_placement': event_placement(bag),
        'diagnostics': {
            'messages': bag.diagnostics_count,
            'non_ok': [{'name': e.name, 'level': e.level, 'message': e.message,
                        'first_at_s': e.first_t_recv - float(js.t_recv[0]), 'count': e.count}
                       for e in bag.diagnostic_events],
        },
    }


DEFINITIONS = {
    'time_base': 'joint_states header stamps (plant sim time), 0 at the first state of the bag; '
                 'events with only a receive time sit at the newest state received before them',
    'tilt_recovery': {
        'signal': 'theta (pendulum angle, 0 = upright), reference 0, step theta0 -> 0 where '
                  'theta0 is theta at the segment start',
        'settling_time': 'first time after which |theta| <= max(2% |theta0|, 1 mrad) until the '
                         'segment ends (and for at least 0.5 s)',
        'overshoot': 'peak of theta on the other side of zero (deg)',
        'rise_time': 'time from |theta| = 0.9 |theta0| to |theta| = 0.1 |theta0| (first '
                     'crossings, interpolated)',
        'not_excited': '|theta0| < 0.5 deg: the specification rows are n/a',
    },
    'cart_step': {
        'signal': 'x (cart position), reference x_ref, step x0 -> x_ref where x0 is x at the '
                  'set-point change',
        'settling_time': 'first time after which |x - x_ref| <= max(2% |x_ref - x0|, 1 mm) '
                         'until the segment ends (and for at least 0.5 s)',
        'overshoot': 'largest pendulum tilt max |theta| during the move (deg); the cart '
                     'overshoot beyond x_ref is reported in % of the step',
        'rise_time': 'time from 10% to 90% of the step x0 -> x_ref (first crossings)',
        'not_excited': '|x_ref - x0| < 5 mm: the specification rows are n/a',
    },
    'disturbance': {
        'signal': 'theta (reference 0) and x (reference x_ref) after a push on the '
                  'disturbance topic (force.x N at the rod centre of mass, for the plant '
                  'parameter disturbance_duration, which the bag does not hold); t = 0 at the '
                  'last state before the push acts',
        'peak_tilt': 'max |theta| after the push (deg), judged against the overshoot limit '
                     '(10 deg): a push has no reference step, so the overshoot of the paper is '
                     'undefined; the angle limit is applied to the tilt the push causes',
        'settling_time': 'recovery time: first time after which |theta| <= max(2% peak '
                         '|theta|, 1 mrad) until the segment ends (and for at least 0.5 s), '
                         'measured from the push',
        'rise_time': 'not defined (no reference step): always n/a',
        'cart': 'peak excursion max |x - x_ref| (m) and the return into max(2% of it, '
                '1 mm) of x_ref, without a specification',
        'not_excited': 'theta moves less than 0.5 deg from its value at the push: n/a',
    },
    'peak_abs_voltage': 'max |V| over the commands in the segment',
    'control_energy': 'sum of V_k^2 (t_k+1 - t_k), commands held until the next one (V^2 s)',
    'final_errors': 'mean of x - x_ref and of theta over the last 0.5 s of the segment',
}


def summary_rows(report: dict[str, Any]) -> Sequence[dict[str, Any]]:
    """Flatten the specification tables of all segments for a terminal or Markdown table."""
    rows = []
    for seg in report['segments']:
        for row in seg['spec_table']:
            rows.append({'segment': seg['index'], 'kind': seg['kind'], **row})
    return rows
