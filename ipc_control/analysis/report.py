"""
The typed report of a recorded run: ``analyse(bag)`` gives a ``RunReport``.

``RunReport.to_dict()`` is what report.json holds. Pure (no ROS). The segments and their
metrics come from ``segments``; this module adds what holds for the whole run: the bag, the
recording check, the topics the bag lacks, the run's extremes, the loop timing, how exactly
events are placed, the non-OK diagnostics. Renderers (``render``, ``plots``) read the typed
report; the JSON form is for files and other tools.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
import math
from typing import Any, Sequence

from ipc_control.analysis import gaps as gap_check, loop_timing, metrics
from ipc_control.analysis.latch import LatchedInterval
from ipc_control.analysis.segment_report import (
    analyse_segment, check_recording, latch_text, SegmentReport)
from ipc_control.analysis.segments import MIN_SEGMENT_SAMPLES, Segment, split_run
from ipc_control.bag.reader import BagData, COMMAND_INFO, DIAGNOSTICS, DISTURBANCE, GAIN
import numpy as np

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
class BagSummary:
    """What the bag is: its file, storage, topics and the plant time it spans."""

    path: str
    storage: str
    ros_distro: str | None
    custom_data: dict[str, str]
    topics: dict[str, dict[str, Any]]
    topic_names: dict[str, str]
    duration_s: float
    dropped_messages: Any


@dataclass(frozen=True)
class MissingTopic:
    """An optional topic the analysis uses that the bag lacks, and what it does instead."""

    topic: str
    fallback: str


@dataclass(frozen=True)
class RunExtremes:
    """Peak |theta|, |x| and |V| over the whole controlled run (what a demo prints)."""

    max_abs_theta_deg: float
    max_abs_x_m: float
    max_abs_voltage_v: float


@dataclass(frozen=True)
class EventPlacement:
    """How far an event may be placed from the state it acted on (s); a note when unreliable."""

    uncertainty_s: float | None = None
    note: str | None = None


@dataclass(frozen=True)
class NonOkDiagnostic:
    """A non-OK diagnostics status: who, how bad, what, first seen (s from the first state)."""

    name: str
    level: int
    message: str
    first_at_s: float
    count: int


@dataclass(frozen=True)
class Latched:
    """A latched fault of the controller (plant time, s): not a loss, a deliberate silence."""

    fault: str
    reason: str
    latched_at_s: float
    rearmed_at_s: float | None
    silent_states: int
    reports: int
    text: str


@dataclass(frozen=True)
class DiagnosticsSource:
    """Whose /diagnostics statuses the analysis used, and the robots it left out."""

    robot_namespace: str
    namespaces: tuple[str, ...]
    skipped: int
    note: str | None


@dataclass(frozen=True)
class RunReport:
    """The machine-readable report of one run."""

    bag: BagSummary
    specification: metrics.Specification
    x_ref_source: str
    x_ref_default_m: float
    control_start_s: float
    segments: tuple[SegmentReport, ...]
    segment_notes: tuple[str, ...]
    recording: gap_check.RecordingCheck
    latched: tuple[Latched, ...]
    controller_missed_cycles: int | None
    diagnostics_source: DiagnosticsSource
    missing_topics: tuple[MissingTopic, ...]
    run_extremes: RunExtremes
    loop_timing: loop_timing.LoopTiming
    receive_clock: str | None
    timing_note: str | None
    event_placement: EventPlacement
    diagnostics_messages: int
    non_ok: tuple[NonOkDiagnostic, ...]

    def to_dict(self) -> dict[str, Any]:
        """Return the report as report.json holds it (JSON-safe: NaN and inf are null)."""
        return clean_json({
            'bag': asdict(self.bag),
            'specification': asdict(self.specification),
            'definitions': DEFINITIONS,
            'x_ref_source': self.x_ref_source,
            'x_ref_default_m': self.x_ref_default_m,
            'control_start_s': self.control_start_s,
            'segments': [seg.to_dict() for seg in self.segments],
            'segment_notes': list(self.segment_notes),
            'recording': recording_summary(self.recording),
            'latched': [asdict(item) for item in self.latched],
            'missing_topics': [asdict(m) for m in self.missing_topics],
            'run_extremes': asdict(self.run_extremes),
            'loop_timing': {**self.loop_timing.to_dict(),
                            'controller_missed_cycles': self.controller_missed_cycles,
                            'unanswered_runs': [asdict(g) for g in
                                                self.recording.unanswered_runs]},
            'receive_clock': self.receive_clock,
            'timing_note': self.timing_note,
            'event_placement': asdict(self.event_placement),
            'diagnostics': {'messages': self.diagnostics_messages,
                            **asdict(self.diagnostics_source),
                            'non_ok': [asdict(d) for d in self.non_ok]},
        })


def clean_json(value: Any) -> Any:
    """Make a value JSON-safe: numpy scalars to Python, NaN and inf to None."""
    if isinstance(value, dict):
        return {str(k): clean_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean_json(v) for v in value]
    if hasattr(value, 'item') and not isinstance(value, (str, bytes)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def recording_summary(recording: gap_check.RecordingCheck) -> dict[str, Any]:
    """Return the report's ``recording`` section: every stream's check and every gap."""
    return {
        'lossless': recording.lossless,
        'period_s': recording.period_s,
        'lockstep': recording.lockstep,
        'gap_count': len(recording.gaps),
        'missing_s': missing_seconds(recording),
        'streams': [{'stream': c.stream, 'checked': c.checked, 'samples': c.samples,
                     'missing': c.missing, 'missing_s': c.missing_s, 'rule': c.rule,
                     'gaps': len(c.gaps)} for c in recording.streams],
        'gaps': [asdict(g) for g in recording.gaps],
    }


def missing_seconds(recording: gap_check.RecordingCheck) -> float:
    """Return the plant time of all the recording's gaps together (s)."""
    return float(sum(g.duration_s for g in recording.gaps))


MISSING_TOPIC_FALLBACKS = {
    GAIN: 'the gain of each segment is unknown (shown as "not in the bag") and gain changes '
          'do not start segments',
    DIAGNOSTICS: 'no x_ref from /diagnostics and no loop mode: command_info is checked for '
                 'gaps as from a timer loop (one unanswered state in a row allowed)',
    COMMAND_INFO: 'x_ref changes come from /diagnostics (only as timely as its period, 1 s) '
                  'or --x-ref, and commands are checked for gaps by receive order only',
    DISTURBANCE: 'pushes are not seen: a push does not start a segment and its response is '
                 'measured as part of the segment before it',
}


def missing_topics(bag: BagData) -> tuple[MissingTopic, ...]:
    """List the optional topics the analysis uses that the bag lacks, and what it does instead."""
    return tuple(MissingTopic(key, text) for key, text in MISSING_TOPIC_FALLBACKS.items()
                 if key not in bag.topic_names)


def _sim_time_clock(bag: BagData) -> bool:
    return (bag.custom_data.get(RECEIVE_CLOCK_KEY) or '').startswith(SIM_TIME_PREFIX)


def timing_note(bag: BagData) -> str | None:
    """Warn when the receive timestamps cannot measure loop timing (a sim-time recorder)."""
    return SIM_TIME_TIMING_NOTE if _sim_time_clock(bag) else None


def event_placement(bag: BagData) -> EventPlacement:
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
        return EventPlacement()
    skew = js.t_recv + bag.recv_origin_ns / 1.0e9 - js.t_stamp
    spread = float(np.max(skew) - np.min(skew))
    period = float(np.median(np.diff(js.t_stamp)))
    if spread <= SKEW_PERIODS * period:
        return EventPlacement(spread)
    return EventPlacement(spread, (
        f'the sim-time recorder fell behind: its receive times ran from {np.min(skew):+.3f} s '
        f'to {np.max(skew):+.3f} s off the state stamps, so gain changes, set-point changes '
        f'and pushes may be placed up to {spread:.2f} s away from the state they acted on and '
        'the segment boundaries are unreliable; record with wall time (the default)'))


def run_extremes(bag: BagData, segments: Sequence[Segment]) -> RunExtremes:
    """Peak |theta|, |x| and |V| over the whole controlled run (what a demo prints)."""
    js = bag.joint_states
    sl = slice(segments[0].i_start, segments[-1].i_end)
    voltage = bag.voltage.values
    return RunExtremes(float(np.degrees(np.nanmax(np.abs(js.theta[sl])))),
                       float(np.nanmax(np.abs(js.x[sl]))),
                       float(np.nanmax(np.abs(voltage))) if voltage.size else 0.0)


def latched_report(latched: Sequence[LatchedInterval], t_stamp: np.ndarray) -> tuple[
        Latched, ...]:
    """Return the latched intervals in plant time, each with its sentence."""
    t0 = float(t_stamp[0])
    return tuple(Latched(
        iv.fault, iv.reason, float(t_stamp[iv.i_latch]) - t0,
        None if iv.i_rearm is None else float(t_stamp[iv.i_rearm]) - t0, iv.silent_states,
        iv.reports, latch_text(iv, t_stamp)) for iv in latched)


def silent_command_intervals(latched: Sequence[LatchedInterval],
                             commands: int) -> tuple[int, ...]:
    """Return the latched loop's command intervals: from its latching command to the re-arm."""
    return tuple(k for iv in latched for k in range(
        iv.latch_command, commands - 1 if iv.rearm_command is None else iv.rearm_command))


def controller_missed_cycles(bag: BagData) -> int | None:
    """Cycles the controller reported missed during the bag (last report minus first)."""
    counts = [r.missed_cycles for r in bag.controller_reports if r.missed_cycles is not None]
    return counts[-1] - counts[0] if counts else None


def diagnostics_source(bag: BagData) -> DiagnosticsSource:
    """Whose statuses were used; a note when the bag's /diagnostics hold several robots."""
    others = [ns for ns in bag.status_namespaces if ns != bag.robot_namespace]
    note = None
    if others:
        note = (f'/diagnostics holds the statuses of {len(bag.status_namespaces)} robots '
                f'({", ".join(bag.status_namespaces)}); only those of '
                f'{bag.robot_namespace} (the namespace of its joint_states) were used, '
                f'{bag.statuses_skipped} of the others left out')
    return DiagnosticsSource(bag.robot_namespace, bag.status_namespaces, bag.statuses_skipped,
                             note)


def analyse(bag: BagData, spec: metrics.Specification = metrics.Specification(),
            x_ref_default: float = 0.0) -> RunReport:
    """Build the report of a run."""
    js = bag.joint_states
    split = split_run(bag, x_ref_default)
    segments = list(split.segments)
    recording = check_recording(bag, segments, split.latched)
    return RunReport(
        bag=BagSummary(
            path=str(bag.path), storage=bag.storage, ros_distro=bag.ros_distro,
            custom_data=bag.custom_data, topics=bag.topics, topic_names=bag.topic_names,
            duration_s=float(js.t_stamp[-1] - js.t_stamp[0]), dropped_messages=bag.dropped),
        specification=spec,
        x_ref_source=(bag.x_ref_source if bag.x_ref is not None
                      else f'not in the bag; assumed {x_ref_default:g} m'),
        x_ref_default_m=x_ref_default,
        control_start_s=float(js.t_stamp[segments[0].i_start] - js.t_stamp[0]),
        segments=tuple(analyse_segment(bag, s, spec, recording) for s in segments),
        segment_notes=split.notes,
        recording=recording,
        latched=latched_report(split.latched, js.t_stamp),
        controller_missed_cycles=controller_missed_cycles(bag),
        diagnostics_source=diagnostics_source(bag),
        missing_topics=missing_topics(bag),
        run_extremes=run_extremes(bag, segments),
        loop_timing=loop_timing.loop_timing(js.t_recv, bag.voltage.t_recv,
                                            silent_command_intervals(
                                                split.latched, bag.voltage.t_recv.size),
                                            bool(bag.lockstep)),
        receive_clock=bag.custom_data.get(RECEIVE_CLOCK_KEY),
        timing_note=timing_note(bag),
        event_placement=event_placement(bag),
        diagnostics_messages=bag.diagnostics_count,
        non_ok=tuple(NonOkDiagnostic(e.name, e.level, e.message,
                                     e.first_t_recv - float(js.t_recv[0]), e.count)
                     for e in bag.diagnostic_events),
    )


@dataclass(frozen=True)
class SummaryRow:
    """One specification row of one segment, for a terminal or Markdown table."""

    segment: int
    kind: str
    row: metrics.SpecRow


def summary_rows(report: RunReport) -> list[SummaryRow]:
    """Flatten the specification tables of all segments."""
    return [SummaryRow(seg.index, seg.kind, row) for seg in report.segments
            for row in seg.spec_table]


DEFINITIONS = {
    'time_base': 'joint_states header stamps (plant sim time), 0 at the first state of the bag',
    'response_start': "control start = the last state of the plant's hold (identical "
                      'consecutive states), or the state the first command answered; a gain '
                      'change at the first command carrying the new gain version '
                      '(command_info; else the first command after the gain message); a '
                      'set-point change at the first command carrying it; a push at the state '
                      'the plant reports it acted after (its /diagnostics; else by receive '
                      'order: in lockstep the state the first command after it answered, '
                      'otherwise the newest state before it); a reset at the end of its hold',
    'gaps': 'messages a publisher sent that the bag lacks. joint_states: a stamp step longer '
            'than 1.5 publish periods; commands: consecutive controlled states no recorded '
            'command answers (none allowed in lockstep, one in a row when the mode is not '
            'known), outside latched intervals; a loop known to run on a timer answers the '
            'newest state, so there only a command_info count that differs from the command '
            'count is a loss; command_info: missing state stamps on the same grid',
    'latched_interval': "the controller's /diagnostics report a latched fault: from the state "
                        'its first 0 V command answered (fault latched) to the state the first '
                        'command of the re-armed loop answered; a timer loop is silent there '
                        'on purpose (no gap), and no segment covers it',
    'missed_cycles': 'loop timing, not recording: command intervals (receive times) longer '
                     'than 2 x the median count round(interval / mean) - 1 missed cycles '
                     '(none in lockstep: no timer); '
                     "the controller's own count is its /diagnostics missed_cycles",
    'segments': 'a segment of fewer than 2 states is merged into the segment right after it, '
                'or dropped when a latch, a hold or the end of the bag follows '
                '(segment_notes)',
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
