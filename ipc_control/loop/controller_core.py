"""
The controller without ROS.

Which state it takes, what each cycle commands, when it latches, which gain it applies, and
what its /diagnostics report says.

``ipc_control/nodes/controller.py`` converts messages and parameters, owns the publishers,
timers and the ROS graph queries, and calls this with plain values; every decision is here and
runs without a ROS process (``test/test_controller_core.py``). Times: ``now`` is the loop clock
(the node's clock with use_sim_time, else monotonic), ``wall`` is always monotonic.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any, Callable, Mapping, Protocol, Sequence

from ipc_control.design.gain_check import GainCheck
from ipc_control.loop.control_law import compute_command, GainHolder
from ipc_control.loop.safety import (
    FAULT_WATCHDOG, JointStateParser, SafetyMonitor, State, x_ref_violation)
from ipc_control.loop.set_point import SampledModel, set_point_problem
from ipc_control.loop.sources import (
    PublisherSeries, SourceVerdict, UNKNOWN_NAME_GRACE_S, WRITER_BOUND, WRITER_FOREIGN,
    WRITER_UNIDENTIFIED)
from ipc_control.loop.stats import LoopSummary
from ipc_lmi.bounded_log import clip, RateLimitedLog, shape_of
from ipc_lmi.cdr import JointStateReader
from ipc_lmi.contract import (
    DIAG_COMMAND_READERS, DIAG_ERROR, DIAG_FAULT, DIAG_FAULT_REASON, DIAG_GAIN_VERSION,
    DIAG_GAINS_REFUSED, DIAG_INFO_READERS, DIAG_MISSED_CYCLES, DIAG_MODE, DIAG_OK,
    DIAG_STATES_DROPPED, DIAG_WARN, DIAG_X_REF, GAIN_REFUSAL_CAUSES, GAIN_SIZE, GAIN_TOPIC,
    JOINT_STATES_TOPIC, LOCKSTEP_MODE, LOOP_THREAD_MODE, NO_FAULT, ROS_TIMER_MODE)
from ipc_lmi.errors import GainRejectedError, IpcLmiError

LOG_THROTTLE_S = 1.0  # at most one log line a second for repeating warnings
# After a latched fault the loop sends this many 0 V commands, then nothing: the plant holds
# 0 V (zero-order hold, and its own command timeout), and a plant reset right after holds the
# robot until the first command of the re-armed loop (docs/reliability.md, recovery).
FAULT_ZERO_COMMANDS = 5
# A wall-clock check this many times per stale_timeout sends 0 V within stale_timeout plus a
# third of it after the last state, in both timed modes: the loop alone would add a whole
# period, and with use_sim_time a stopped plant stops /clock and the control timer with it.
FAILSAFE_CHECKS_PER_TIMEOUT = 3
# A message's writer must be identified as the bound node: states from another writer are
# dropped, by cause; a gain whose writer the graph cannot name waits this long (s) to be named
# the bound gain service, then is refused (one that published and left is never named).
WRITER_DROP_CAUSES = {WRITER_FOREIGN: 'foreign_publisher',
                      WRITER_UNIDENTIFIED: 'unidentified_publisher'}
GAIN_IDENTIFY_GRACE_S = UNKNOWN_NAME_GRACE_S
# The writer of one gain: (verdict, node name), asked when the gain is judged.
WriterVerdict = Callable[[], tuple[str, str]]


class Log(Protocol):
    """The part of rclpy's logger the core writes to (any object with these methods)."""

    def info(self, message: str, **kwargs: Any) -> Any: ...

    def warning(self, message: str, **kwargs: Any) -> Any: ...

    def error(self, message: str, **kwargs: Any) -> Any: ...


@dataclass(frozen=True)
class Outgoing:
    """One command to publish, with what its command_info record names."""

    voltage: float
    version: int
    state: State
    stamp: float


def format_gain(gain: Sequence[float]) -> str:
    """Format a gain for a log line."""
    return '[' + ', '.join(f'{k:.4f}' for k in gain) + ']'


class ControllerCore:
    """The loop's state and decisions; the node publishes what it returns."""

    def __init__(self, *, holder: GainHolder, monitor: SafetyMonitor, parser: JointStateParser,
                 check_gain: Callable[[object], GainCheck], mode: str, x_ref: float,
                 v_max: float, watchdog_timeout: float, gain_source: str,
                 loop_now: Callable[[], float], log: Log) -> None:
        self.holder = holder
        self.monitor = monitor
        self.parser = parser
        self.mode = mode
        self.lockstep = mode == LOCKSTEP_MODE
        self.x_ref = x_ref  # one float: the loop reads it each cycle, a set replaces it
        self.v_max = v_max
        self.watchdog_timeout = watchdog_timeout
        self.gain_source = gain_source
        self._check_gain = check_gain
        self._loop_now = loop_now
        self._log = log
        # States from one publisher only, by its message numbers; rebound after the watchdog.
        self.series = PublisherSeries(rebind_after_s=watchdog_timeout)
        self._state_reader = JointStateReader()   # the bytes of joint_states (one layout)
        # Messages dropped or refused for their writer; one bounded log line per cause.
        self.writer_drops = {cause: 0 for cause in WRITER_DROP_CAUSES.values()}
        self.gains_refused = {cause: 0 for cause in GAIN_REFUSAL_CAUSES}
        self.refusal_log = RateLimitedLog(log.warning)
        # The newest valid state, its arrival time on the loop clock and its header stamp (s).
        self.latest: tuple[State, float, float] | None = None
        self.last_state_wall: float | None = None
        self.states_received = 0
        self.saturated_cycles = 0
        self.gains_accepted = 0
        self.gains_rejected = 0
        self.last_gain_rejection = ''
        self.fault_commands_sent = 0
        self.failsafe_sent = False
        # A gain whose writer the graph could not name yet (or beside an unnamed publisher):
        # judged again at each graph check, refused after GAIN_IDENTIFY_GRACE_S; a gain of the
        # bound service refused for a foreign publisher is asked again once that one is gone.
        self.deferred_gain: tuple[list[float], WriterVerdict, float] | None = None
        self.gain_refused_foreign = False
        # Publishers on joint_states and gain other than the bound nodes (graph check).
        self.foreign: dict[str, tuple[str, ...]] = {JOINT_STATES_TOPIC: (), GAIN_TOPIC: ()}

    # ---------------------------------------------------------------- the cycle
    def cycle(self, now: float) -> Outgoing | None:
        """Do one cycle: safety check, control law; return the command (None: send nothing)."""
        latest = self.latest
        if latest is None:
            return None  # no state yet: nothing to act on, nothing is commanded
        state, received, stamp = latest
        snapshot = self.holder.snapshot()
        age = 0.0 if self.lockstep else now - received
        if self.monitor.check(state, age, now):
            command = compute_command(snapshot, state, self.x_ref, self.v_max)
            voltage = command.voltage
            if command.saturated:
                self.saturated_cycles += 1
            self.fault_commands_sent = 0
        else:
            voltage = 0.0
            self.report_fault()
            if self.monitor.fault is not None and not self.lockstep:
                # Latched: a few 0 V commands, then silence, so that a plant reset holds the
                # robot until the re-armed loop commands (lockstep answers every state).
                if self.fault_commands_sent >= FAULT_ZERO_COMMANDS:
                    return None
                self.fault_commands_sent += 1
        return Outgoing(voltage, snapshot.version, state, stamp)

    def zero_between_cycles(self) -> Outgoing:
        """Return 0 V outside a cycle; its record names the newest state, the one gone stale."""
        latest = self.latest
        if latest is None:  # its callers run only once a state was stored (last_state_wall)
            raise IpcLmiError('no state was stored: nothing to send 0 V between cycles for')
        state, _, stamp = latest
        return Outgoing(0.0, self.holder.snapshot().version, state, stamp)

    def report_fault(self) -> None:
        """Log a newly latched fault once."""
        fault = self.monitor.take_new_fault()
        if fault is not None:
            self._log.error(f'FAULT {fault.kind}: {fault.message}; commanding 0 V until '
                            're-armed (service ~/rearm)')

    # ---------------------------------------------------------------- states
    def take_state(self, names: Sequence[str], position: Sequence[float],
                   velocity: Sequence[float], stamp: float, number: int, wall: float,
                   writer: str, undecodable: str | None = None) -> bool:
        """
        Store a state if its writer is the bound plant, it is its series' next and it is valid.

        ``writer`` is the verdict on the message's writer (loop/sources.py, WRITER_*).
        ``undecodable``: why the message's bytes are no JointState (then the fields are
        empty); it is dropped as malformed, after the writer and series checks as any other.
        """
        # The series rebinds after the same silence that trips the watchdog: latch it first,
        # whichever callback runs first, so no state of a new publisher is used while armed.
        self.trip_on_silence(wall)
        if writer != WRITER_BOUND:
            cause = WRITER_DROP_CAUSES.get(writer, WRITER_DROP_CAUSES[WRITER_UNIDENTIFIED])
            self.writer_drops[cause] += 1
            self.refusal_log(cause, f'dropped joint_states ({cause}): its writer is not '
                             'state_source_node in this namespace')
            return False
        if self.series.unbound(wall):
            self.parser.forget()  # a new binding: its time may start afresh (a new plant)
        if not self.series.admits(number, wall):
            self.refusal_log('other_publisher', 'dropped joint_states (other_publisher): not '
                             "the next of the bound series' message numbers")
            return False
        if undecodable is not None:
            self.parser.refuse(undecodable)
        if undecodable is not None or not self._store_state(names, position, velocity, stamp,
                                                            wall):
            cause = self.parser.last_drop_cause
            self.refusal_log(cause, f'dropped joint_states ({cause}): '
                             f'{self.parser.last_drop_reason}')
            return False
        self.series.took(number, wall)
        return True

    def take_serialized_state(self, data: bytes, number: int, wall: float, writer: str) -> bool:
        """``take_state`` for a JointState's serialized bytes (``ipc_lmi/cdr.py``)."""
        fields = self._state_reader.read(data)
        if isinstance(fields, str):
            return self.take_state((), (), (), 0.0, number, wall, writer, undecodable=fields)
        return self.take_state(fields.names, fields.position, fields.velocity, fields.stamp,
                               number, wall, writer)

    def _store_state(self, names: Sequence[str], position: Sequence[float],
                     velocity: Sequence[float], stamp: float, wall: float) -> bool:
        state = self.parser.parse(names, position, velocity, stamp)
        if state is None:
            return False
        self.last_state_wall = wall
        self.failsafe_sent = False
        self.states_received += 1
        # The loop thread's clock is the wall clock: there a state's arrival is ``wall`` (taken
        # at a deadline, it came earlier); the other loops take each state as it comes.
        now = wall if self.mode == LOOP_THREAD_MODE else self._loop_now()
        if now <= 0.0 and self.mode == ROS_TIMER_MODE:
            # No /clock yet (this state's writer matched first): the state's own plant time
            # stands for its arrival, or the first cycle would find it as old as the plant.
            now = stamp
        previous = self.latest
        if previous is not None and self.monitor.note_stamp_gap(stamp - previous[2]):
            self._log.warning(
                f'plant time advanced {(stamp - previous[2]) * 1e3:.0f} ms between two states '
                'received (a stalled plant catching up, or states lost)',
                throttle_duration_sec=LOG_THROTTLE_S)
        self.latest = (state, now, stamp)
        return True

    def failsafe_at(self) -> float | None:
        """
        Return the wall time after which ``failsafe_due`` sends 0 V; None while none is due.

        The loop thread sleeps until then when it falls before its next deadline (states
        stopped), so the 0 V goes out ``stale_timeout`` after the last state, between cycles.
        """
        last = self.last_state_wall
        # A latched loop is silent on purpose: a 0 V here would end a plant's post-reset hold.
        if last is None or self.failsafe_sent or self.monitor.fault is not None:
            return None
        return last + self.monitor.limits.stale_timeout

    def failsafe_due(self, wall: float) -> bool:
        """Tell whether 0 V must go out now: states stopped for stale_timeout (once)."""
        due = self.failsafe_at()
        if due is None:
            return False
        if wall > due:
            self.failsafe_sent = True
            self.monitor.stale_holds += 1
            return True
        return False

    def trip_on_silence(self, wall: float) -> bool:
        """Latch the watchdog if no state was taken for watchdog_timeout; True if silent."""
        last = self.last_state_wall
        if last is None or wall - last <= self.watchdog_timeout:
            return False
        self.monitor.trip(FAULT_WATCHDOG, f'no joint_states for {wall - last:.2f} s (wall '
                          f'clock), watchdog_timeout {self.watchdog_timeout:g} s',
                          self._loop_now())
        self.report_fault()
        return True

    def rearm(self, wall: float) -> tuple[bool, str]:
        """Clear a latched fault if the newest state is fresh and within the limits."""
        latest = self.latest
        state, age = None, math.inf
        if latest is not None:
            state = latest[0]
            if self.lockstep:
                fresh = (self.last_state_wall is not None
                         and wall - self.last_state_wall <= self.watchdog_timeout)
                age = 0.0 if fresh else math.inf
            else:
                age = self._loop_now() - latest[1]
        done, message = self.monitor.rearm(state, age)
        if done:
            self._log.info(f'rearm: {message}')
        else:
            self._log.warning(f'rearm refused: {message}')
        return done, message

    def x_ref_refusal(self, x_ref: object, model: SampledModel,
                      x_from: float | None = None) -> str | None:
        """
        Return why a new set-point is refused (the old one stays); None if it is taken.

        Refused: not a finite double strictly inside x_limit, or a step (from rest at the
        set-point in force, or at ``x_from``) that the gain in force would take out of the safe
        travel or tilt (loop/set_point.py).
        """
        limits = self.monitor.limits
        problem = x_ref_violation(x_ref, limits.x_limit)
        if problem is None and isinstance(x_ref, float):    # x_ref_violation made sure
            problem = set_point_problem(
                model, self.holder.snapshot().gain, self.x_ref if x_from is None else x_from,
                x_ref, self.v_max, limits.x_limit, limits.theta_limit)
        return None if problem is None else f'{problem}; kept x_ref={self.x_ref}'

    # ---------------------------------------------------------------- gains
    def note_foreign(self, topic: str, verdict: SourceVerdict) -> SourceVerdict:
        """Remember the foreign publishers on ``topic`` (a warning when they change)."""
        if verdict.foreign != self.foreign[topic] and verdict.foreign:
            self._log.warning(f'foreign publisher(s) on {topic}: {", ".join(verdict.foreign)}')
        self.foreign[topic] = verdict.foreign
        return verdict

    def offer_gain(self, data: Sequence[float], layout_problem: str | None,
                   gain_verdict: Callable[[], SourceVerdict], writer: WriterVerdict,
                   wall: float) -> None:
        """
        Apply a gain from the gain topic, or refuse it with a reason, or defer it.

        Refused: a garbage layout or size, a writer the graph lists under another node, a
        foreign node publishing on gain, a gain the policy refuses (the old gain stays in
        force). Deferred: the writer, or another publisher on gain, has no node name yet;
        ``retry_deferred_gain`` judges it again, and refuses it once GAIN_IDENTIFY_GRACE_S
        passed without the writer named as the bound gain service. A newer gain replaces a
        deferred one. ``writer`` and ``gain_verdict`` are asked only once the layout is right.
        """
        self.deferred_gain = None
        if layout_problem is not None:   # the contract's GAIN_LAYOUT, or empty
            self._refuse_gain('layout', shape_of(data), layout_problem)
        elif len(data) != GAIN_SIZE:
            self._refuse_gain('layout', shape_of(data), f'K has {GAIN_SIZE} entries')
        else:
            self._judge_gain([float(value) for value in data], gain_verdict, writer, wall, wall)

    def retry_deferred_gain(self, gain_verdict: Callable[[], SourceVerdict],
                            wall: float) -> None:
        """Judge a deferred gain again (at a graph check)."""
        deferred, self.deferred_gain = self.deferred_gain, None
        if deferred is not None:
            gain, writer, since = deferred
            self._judge_gain(gain, gain_verdict, writer, since, wall)

    def _judge_gain(self, gain: list[float], gain_verdict: Callable[[], SourceVerdict],
                    writer: WriterVerdict, since: float, wall: float) -> None:
        shape = shape_of(gain)
        verdict, name = writer()
        if verdict == WRITER_FOREIGN:
            self._refuse_gain('foreign_publisher', shape, f'published by {name}, not by '
                              f'{self.gain_source} (the bound gain service)')
            return
        if verdict != WRITER_BOUND:
            if wall - since < GAIN_IDENTIFY_GRACE_S:
                self.deferred_gain = (gain, writer, since)
                return
            self._refuse_gain(
                'unidentified_publisher', shape,
                f'its publisher was not identified as {self.gain_source} within '
                f'{GAIN_IDENTIFY_GRACE_S:g} s (it left, or it is no ROS node)')
            return
        sources = gain_verdict()
        if sources.foreign:
            self.gain_refused_foreign = True
            self._refuse_gain(
                'foreign_publisher', shape,
                f'gain has publishers other than {self.gain_source}: '
                f'{", ".join(sources.foreign)}; a gain is applied only while the bound '
                'gain service is its sole publisher')
            return
        if sources.undecided:
            self.deferred_gain = (gain, writer, since)
            return
        keep = self.holder.snapshot()
        try:
            check = self._check_gain(gain)
        except GainRejectedError as err:
            self._refuse_gain('policy', shape, str(err))
            return
        new = self.holder.swap(gain, source='gain topic')
        self.gains_accepted += 1
        self._log.info(
            f'applied gain version {new.version}: K={format_gain(new.gain)} (was '
            f'{format_gain(keep.gain)}); sampled spectral radius '
            f'{check.sampled_spectral_radius:.4f}')

    def _refuse_gain(self, cause: str, shape: str, reason: str) -> None:
        """Count a refused gain by cause; log one bounded line (its shape, never its data)."""
        keep = self.holder.snapshot()
        self.gains_rejected += 1
        self.gains_refused[cause] += 1
        self.last_gain_rejection = clip(reason)
        self.refusal_log(f'gain {cause}', f'refused gain ({shape}): {reason}; kept version '
                         f'{keep.version} K={format_gain(keep.gain)}')

    # ---------------------------------------------------------------- diagnostics
    def report(self, summary: LoopSummary, nominal_rate_hz: float, loop_running: bool,
               readers: Mapping[str, int]) -> tuple[int, str, dict[str, object]]:
        """Return the /diagnostics level (contract DIAG_*), message and values."""
        fault = self.monitor.fault
        if not loop_running:
            level, message = DIAG_ERROR, 'loop thread stopped: no commands'
        elif fault is not None:
            level, message = DIAG_ERROR, f'FAULT {fault.kind}: {fault.message}'
        elif self.latest is None:
            level, message = DIAG_WARN, 'waiting for joint_states'
        elif any(self.foreign.values()):
            level, message = DIAG_WARN, 'foreign publishers: ' + '; '.join(
                f'{topic}: {", ".join(names)}' for topic, names in self.foreign.items() if names)
        elif summary.window_missed:
            level, message = DIAG_WARN, f'{summary.window_missed} missed cycles'
        else:
            level, message = DIAG_OK, 'running'
        return level, message, self._values(summary, nominal_rate_hz, readers)

    def _values(self, summary: LoopSummary, nominal_rate_hz: float,
                readers: Mapping[str, int]) -> dict[str, object]:
        snapshot = self.holder.snapshot()
        fault = self.monitor.fault
        drops = self.parser.drops
        ms = 1e3
        return {
            DIAG_MODE: self.mode,
            'rate_hz': summary.rate_hz,
            'nominal_rate_hz': nominal_rate_hz,
            'lateness_p50_ms': summary.lateness.p50 * ms,
            'lateness_p99_ms': summary.lateness.p99 * ms,
            'lateness_max_ms': summary.lateness.peak * ms,
            'period_jitter_p99_ms': summary.period_jitter.p99 * ms,
            DIAG_MISSED_CYCLES: summary.missed_total,
            'missed_cycles_window': summary.window_missed,
            'cycles': summary.cycles_total,
            'compute_p50_us': summary.compute.p50 * 1e6,
            'compute_p99_us': summary.compute.p99 * 1e6,
            'compute_max_us': summary.compute.peak * 1e6,
            'gain': list(snapshot.gain),
            DIAG_GAIN_VERSION: snapshot.version,
            DIAG_COMMAND_READERS: readers[DIAG_COMMAND_READERS],
            DIAG_INFO_READERS: readers[DIAG_INFO_READERS],
            'gain_source': snapshot.source,
            'gains_accepted': self.gains_accepted,
            'gains_rejected': self.gains_rejected,
            'last_gain_rejection': self.last_gain_rejection,
            DIAG_X_REF: self.x_ref,
            'v_max': self.v_max,
            'saturated_cycles': self.saturated_cycles,
            'stale_holds': self.monitor.stale_holds,
            'plant_time_gaps': self.monitor.stamp_gaps,
            'largest_plant_time_gap_ms': self.monitor.largest_stamp_gap * 1e3,
            DIAG_FAULT: fault.kind if fault is not None else NO_FAULT,
            DIAG_FAULT_REASON: fault.message if fault is not None else '',
            'faults_total': self.monitor.faults_total,
            'states_received': self.states_received,
            **{DIAG_STATES_DROPPED[cause]: count for cause, count in drops.as_dict().items()},
            DIAG_STATES_DROPPED['other_publisher']: self.series.dropped,
            **{DIAG_STATES_DROPPED[cause]: count for cause, count in self.writer_drops.items()},
            **{DIAG_GAINS_REFUSED[cause]: count for cause, count in self.gains_refused.items()},
            'foreign_state_publishers': ', '.join(self.foreign[JOINT_STATES_TOPIC]) or 'none',
            'foreign_gain_publishers': ', '.join(self.foreign[GAIN_TOPIC]) or 'none',
            'last_drop_reason': self.parser.last_drop_reason,
        }
