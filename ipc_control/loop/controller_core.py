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
from ipc_control.loop.sources import PublisherSeries, SourceVerdict
from ipc_control.loop.stats import LoopSummary
from ipc_lmi.contract import (
    DIAG_COMMAND_READERS, DIAG_ERROR, DIAG_GAIN_VERSION, DIAG_INFO_READERS, DIAG_MODE, DIAG_OK,
    DIAG_WARN, DIAG_X_REF, GAIN_TOPIC, JOINT_STATES_TOPIC, LOCKSTEP_MODE)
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
        # A gain that came while a publisher on gain had no node name yet: judged at the next
        # graph check (loop/sources.py); a gain refused for a foreign publisher is asked again
        # once that publisher is gone.
        self.deferred_gain: list[float] | None = None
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
                   velocity: Sequence[float], stamp: float, number: int, wall: float) -> bool:
        """Store a state if it is the bound publisher's next (loop/sources.py) and valid."""
        # The series rebinds after the same silence that trips the watchdog: latch it first,
        # whichever callback runs first, so no state of a new publisher is used while armed.
        self.trip_on_silence(wall)
        if not (self.series.admits(number, wall)
                and self._store_state(names, position, velocity, stamp, wall)):
            return False
        self.series.took(number, wall)
        return True

    def _store_state(self, names: Sequence[str], position: Sequence[float],
                     velocity: Sequence[float], stamp: float, wall: float) -> bool:
        # A zero stamp is an unstamped message (not from the plant): value bounds only.
        state = self.parser.parse(names, position, velocity, stamp if stamp > 0.0 else None)
        if state is None:
            return False
        self.last_state_wall = wall
        self.failsafe_sent = False
        self.states_received += 1
        now = self._loop_now()
        if now <= 0.0 and self.mode == 'ros_timer':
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

    def failsafe_due(self, wall: float) -> bool:
        """Tell whether 0 V must go out now: states stopped for stale_timeout (once)."""
        last = self.last_state_wall
        # A latched loop is silent on purpose: a 0 V here would end a plant's post-reset hold.
        if last is None or self.failsafe_sent or self.monitor.fault is not None:
            return False
        if wall - last > self.monitor.limits.stale_timeout:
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

    def x_ref_refusal(self, x_ref: object) -> str | None:
        """Return why a new set-point is refused (the old one stays); None if it is taken."""
        problem = x_ref_violation(x_ref, self.monitor.limits.x_limit)
        return None if problem is None else f'{problem}; kept x_ref={self.x_ref}'

    # ---------------------------------------------------------------- gains
    def note_foreign(self, topic: str, verdict: SourceVerdict) -> SourceVerdict:
        """Remember the foreign publishers on ``topic`` (a warning when they change)."""
        if verdict.foreign != self.foreign[topic] and verdict.foreign:
            self._log.warning(f'foreign publisher(s) on {topic}: {", ".join(verdict.foreign)}')
        self.foreign[topic] = verdict.foreign
        return verdict

    def offer_gain(self, gain: list[float], layout_problem: str | None,
                   gain_verdict: Callable[[], SourceVerdict]) -> None:
        """
        Apply a gain from the gain topic, or refuse it with a reason, or defer it.

        Refused: a garbage layout, a foreign node publishing on gain, a gain the policy refuses
        (the old gain stays in force). Deferred: a publisher on gain has no node name yet
        (``gain_verdict`` is asked only once the layout is right).
        """
        keep = self.holder.snapshot()
        try:
            if layout_problem is not None:   # the contract's GAIN_LAYOUT, or empty
                raise GainRejectedError(layout_problem)
            verdict = gain_verdict()
            if verdict.undecided and not verdict.foreign:
                self.deferred_gain = gain
                return
            if verdict.foreign:
                self.gain_refused_foreign = True
                raise GainRejectedError(
                    f'gain has publishers other than {self.gain_source}: '
                    f'{", ".join(verdict.foreign)}; a gain is applied only while the bound '
                    'gain service is its sole publisher')
            check = self._check_gain(gain)
        except GainRejectedError as err:
            self.gains_rejected += 1
            self.last_gain_rejection = str(err)
            self._log.warning(f'rejected gain {gain}: {err}; kept version {keep.version} '
                              f'K={format_gain(keep.gain)}')
            return
        new = self.holder.swap(gain, source='gain topic')
        self.gains_accepted += 1
        self._log.info(
            f'applied gain version {new.version}: K={format_gain(new.gain)} (was '
            f'{format_gain(keep.gain)}); sampled spectral radius '
            f'{check.sampled_spectral_radius:.4f}')

    def take_deferred_gain(self) -> list[float] | None:
        """Return the deferred gain (to be offered again) and forget it."""
        deferred, self.deferred_gain = self.deferred_gain, None
        return deferred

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
            'missed_cycles': summary.missed_total,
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
            'fault': fault.kind if fault is not None else 'none',
            'fault_reason': fault.message if fault is not None else '',
            'faults_total': self.monitor.faults_total,
            'states_received': self.states_received,
            'states_dropped_malformed': drops.malformed,
            'states_dropped_non_finite': drops.non_finite,
            'states_dropped_implausible': drops.implausible,
            'states_dropped_out_of_order': drops.out_of_order,
            'states_dropped_other_publisher': self.series.dropped,
            'foreign_state_publishers': ', '.join(self.foreign[JOINT_STATES_TOPIC]) or 'none',
            'foreign_gain_publishers': ', '.join(self.foreign[GAIN_TOPIC]) or 'none',
            'last_drop_reason': self.parser.last_drop_reason,
        }
