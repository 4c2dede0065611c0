"""
The plant's simulation loop without ROS: when to publish, how long to wait, what to apply.

Per period: publish the state at sim time t_k; wait (real time: until t_(k+1) is due on the
monotonic clock; as fast as possible: not at all; lockstep: until a ``motor_voltage`` received
after the publish, or ``lockstep_timeout`` wall seconds, when the last command is kept and a
miss counted); apply what came (commands, pushes, resets, parameter changes); advance one
publish period of physics. Waiting is running ROS callbacks: the loop and the callbacks share
one thread, so what a callback puts in the ``Inbox`` is there when ``PlantIo.wait`` returns,
with no hand-over between threads on the lockstep round trip. ``ipc_sim/plant/node.py`` gives
it the ROS side as plain callables (``PlantIo``): run callbacks for a while, publish the state,
publish a report, count readers and writers, tell whether the context still runs, log.
"""
from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Any, Callable

from ipc_sim.plant.core import PlantCore
from ipc_sim.plant.inbox import Inbox, Item, Kind
from ipc_sim.plant.pacing import Pacer, RateWindow
from ipc_sim.plant.parameters import CORE_PARAMETERS, PAUSE_REPORT_PERIOD

DIAGNOSTICS_PERIOD = 1.0    # wall s between /diagnostics reports
WAIT_SLICE = 0.1            # wall s: longest uninterrupted wait, so SIGINT and reports go on
HOLD_PACE = 1.0             # real-time factor of a hold when the plant runs unpaced
# Wall s between two runs of the callbacks as fast as possible: a poll costs 5 us (100 us
# without ``pacing.precise_timers``) against about 50 us per period, so not at every period.
UNPACED_POLL = 0.001
HOLD_READER_POLL = 0.02     # wall s between checks for new subscribers in a lockstep hold
NEW_PEER_GRACE = 0.25       # wall s an answer in flight may take when a new peer matches
# Slack (s) when comparing pause_at with the plant time (stamps are whole nanoseconds).
TIME_SLACK = 1e-9


@dataclass(frozen=True)
class PlantIo:
    """What the loop needs of the node."""

    running: Callable[[], bool]            # the ROS context is still up
    # Run ROS callbacks (they fill the inbox) for at most this many wall s; it may return
    # after the first one ran. 0 = run one that is ready, if any, and return.
    wait: Callable[[float], None]
    poll: Callable[[], None]               # run the callbacks that are ready, wait for none
    publish_state: Callable[[], None]      # joint_states and /clock of the core's state
    publish_report: Callable[[bool], None]  # /diagnostics (paused or not)
    state_readers: Callable[[], int]       # joint_states subscribers
    command_writers: Callable[[], int]     # motor_voltage publishers
    log: Callable[[str], None]


class Stepper:
    """The loop's mode, its waits and what it applies at each period boundary."""

    def __init__(self, core: PlantCore, io: PlantIo, *, real_time_factor: float,
                 lockstep: bool, lockstep_timeout: float, pause_at: float,
                 hold_until_subscribers: int) -> None:
        self.core = core
        self.io = io
        self.inbox = Inbox()
        self.rates = RateWindow()
        self.real_time_factor = real_time_factor
        self.lockstep = lockstep
        self.lockstep_timeout = lockstep_timeout
        self.pause_at = pause_at
        self.hold_until_subscribers = hold_until_subscribers
        self.ignored_in_hold = 0
        self.paced_at: float | None = None  # factor the pacer runs at; None = unpaced
        self._pacer = Pacer()
        self._resets = 0
        self._answered_last = False  # the last paced state got its command in time
        self._polled_at = -UNPACED_POLL  # monotonic time callbacks last ran unpaced

    def run(self) -> None:
        """Run periods until the context shuts down."""
        io, core = self.io, self.core
        self.rates.restart(core.sim_time)
        while io.running():
            mark = self.inbox.commands_received
            holding_in_lockstep = self.lockstep and core.holding
            readers = io.state_readers() if holding_in_lockstep else 0
            writers = io.command_writers() if holding_in_lockstep else 0
            if self.lockstep and self._pause_due():
                self._wait_paused()
                continue  # the pause may have changed the mode, the state or the hold
            io.publish_state()
            self.rates.tick(core.sim_time)
            if self.lockstep:
                self.paced_at = None
                self._wait_lockstep(mark, readers, writers)
            else:
                self._wait_paced(mark)
            self._take_inbox()
            self._do_resets()
            core.advance()
            if self.rates.elapsed() >= DIAGNOSTICS_PERIOD:
                io.publish_report(False)

    def _wait_paced(self, mark: int) -> None:
        """
        Wait until the next period is due; late, give the controller one period to answer.

        The pacer slips rather than build a backlog; and a state that is still unanswered at
        its deadline (the machine is busy) waits up to one more period for its answer while
        the controller has been answering, so the plant never integrates a period on a
        command older than the last state. Sim time then runs slower than wall time: the
        achieved real-time factor on /diagnostics says by how much.
        """
        factor = self.real_time_factor
        if factor <= 0.0:
            if not self.core.holding:
                self.paced_at = None
                now = time.monotonic()
                if now - self._polled_at >= UNPACED_POLL:
                    self._polled_at = now
                    self.io.poll()  # what is ready, between two periods
                return
            factor = HOLD_PACE
        core = self.core
        if self.paced_at != factor:
            self._pacer.start(factor, core.sim_time)
            self.paced_at = factor
        next_time = core.sim_time + core.period
        if self._pacer.check(next_time, core.period):
            core.record_deadline_miss()
        answer_due = not core.holding and self._answered_last
        self._sleep_until(self._pacer.deadline(next_time))
        if answer_due:
            self._run_callbacks(time.monotonic() + core.period / factor,
                                lambda: self.inbox.commands_received > mark)
        self._answered_last = self.inbox.commands_received > mark

    def _wait_lockstep(self, mark: int, readers: int, writers: int) -> None:
        """
        Wait for the answer to the state just published (a command counted after ``mark``).

        Also while holding, so that at most one state ever waits for its answer (a second
        answer in flight would be taken for the answer to the next state, and every later
        command would lag one period): the held state goes out again only after
        ``lockstep_timeout``, or ``NEW_PEER_GRACE`` after a new ``joint_states`` subscriber
        (``readers`` was the count at the publish: it never saw the state) or a new
        ``motor_voltage`` publisher (``writers``: an answer it sent before it matched this plant
        was lost, a volatile topic delivers nothing sent before the match) if no answer came
        meanwhile, rather than after ``lockstep_timeout``, by when the controller's watchdog
        (1 s) has latched. The grace lets an answer that is late, not lost, arrive first, so
        no second answer follows it. Resets wait for the answer too.
        """
        io, core = self.io, self.core
        start = time.monotonic()
        new_peer_at: float | None = None
        while io.running() and self.lockstep:
            if self.inbox.commands_received > mark:
                return
            # Read each time round: a new lockstep_timeout applies to this wait already.
            remaining = start + self.lockstep_timeout - time.monotonic()
            if remaining <= 0.0:
                if not core.holding:
                    core.record_lockstep_miss()
                return
            slice_ = WAIT_SLICE
            if core.holding:
                now = time.monotonic()
                if new_peer_at is None and (io.state_readers() > readers
                                            or io.command_writers() > writers):
                    new_peer_at = now
                # A peer that matched meanwhile may have missed the held state or its answer;
                # but another (the controller, matched already) may have an answer in flight:
                # ask again only if none came within the grace (two answers to one hold make
                # the plant take each later answer one period late, or a state go unanswered).
                if new_peer_at is not None and now - new_peer_at >= NEW_PEER_GRACE:
                    return
                slice_ = HOLD_READER_POLL
            io.wait(min(remaining, slice_))
            if self.inbox:
                self._take_inbox()  # a parameter change applies to this wait already
            if self.rates.elapsed() >= DIAGNOSTICS_PERIOD:
                io.publish_report(False)

    def _pause_due(self) -> bool:
        return 0.0 <= self.pause_at <= self.core.sim_time + TIME_SLACK

    def _wait_paused(self) -> None:
        """
        Stop before publishing the state at ``pause_at`` until pause_at moves past it.

        Nothing is published but /diagnostics, with ``paused`` true and the counters, at once
        and every PAUSE_REPORT_PERIOD: a script waits for the report, acts (parameters of any
        node, pushes, resets), checks the counters, then sets pause_at to its next time.
        """
        self.io.publish_report(True)
        while self.io.running() and self.lockstep and self._pause_due():
            self._run_callbacks(time.monotonic() + PAUSE_REPORT_PERIOD, self.inbox.__bool__)
            if self.inbox:
                self._take_inbox()
                self._do_resets()
            self.io.publish_report(True)
        self.rates.restart(self.core.sim_time)

    def _sleep_until(self, end: float) -> None:
        """
        Sleep until the monotonic time ``end``, then run what came meanwhile.

        Not woken by each callback: at real time the answer comes early in the period and
        applies only at its end, and a wake-up of an idle process costs more than the
        callback (one wake-up per period instead of two: about a fifth less of the plant's
        CPU at real time). Callbacks run at least every WAIT_SLICE, so a parameter service
        answers within that at any real-time factor.
        """
        io = self.io
        while io.running():
            remaining = end - time.monotonic()
            if remaining > 0.0:
                time.sleep(min(remaining, WAIT_SLICE))
            io.poll()
            if remaining <= WAIT_SLICE:
                return

    def _run_callbacks(self, end: float, done: Callable[[], bool] | None = None) -> None:
        """Run ROS callbacks until the monotonic time ``end``, or until ``done()`` holds."""
        io = self.io
        while io.running() and not (done is not None and done()):
            remaining = end - time.monotonic()
            if remaining <= 0.0:
                return
            io.wait(min(remaining, WAIT_SLICE))

    def _take_inbox(self) -> None:
        for item in self.inbox.take_all():
            self._handle(item)

    def _handle(self, item: Item) -> None:
        if item.kind is Kind.COMMAND:
            if self.waiting_for_subscribers():
                self.ignored_in_hold += 1  # still an answer in lockstep; the hold goes on
                return
            self.core.command(item.payload)
        elif item.kind is Kind.DISTURBANCE:
            self.core.disturb(item.payload)
        elif item.kind is Kind.RESET:
            self._resets += 1  # done at the period boundary, after the commands before it
        elif item.kind is Kind.PARAMETERS:
            self._apply_parameters(item.payload)

    def waiting_for_subscribers(self) -> bool:
        """Tell whether a hold goes on until enough joint_states subscribers listen."""
        return (self.core.holding and self.hold_until_subscribers > 0
                and self.io.state_readers() < self.hold_until_subscribers)

    def _apply_parameters(self, changes: dict[str, Any]) -> None:
        core = {k: v for k, v in changes.items() if k in CORE_PARAMETERS}
        if core:
            self.core.update(**core)
        self.lockstep = changes.get('lockstep', self.lockstep)
        self.lockstep_timeout = changes.get('lockstep_timeout', self.lockstep_timeout)
        self.pause_at = changes.get('pause_at', self.pause_at)
        self.io.log('parameters now: ' + ', '.join(
            f'{k}={list(v) if isinstance(v, tuple) else v}' for k, v in changes.items()))

    def _do_resets(self) -> None:
        """Carry out the resets asked for since the last boundary (several count as one)."""
        if self._resets:
            self._resets = 0
            self.core.reset()
            self.io.log(
                f'reset to initial_state {list(self.core.settings.initial_state)} at sim time '
                f'{self.core.sim_time:.3f} s; '
                + ('holding until the next motor_voltage' if self.core.holding
                   else 'running'))
