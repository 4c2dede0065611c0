"""
A loop thread that runs one step at absolute deadlines on the monotonic clock. No ROS in here.

Sleeping until each absolute deadline (not for a fixed interval) keeps the long-run rate
exact; a cycle that wakes after one or more whole deadlines passed serves the latest of them
and counts the others as missed, so the loop never runs a burst of catch-up cycles.

A loop may also have an ``Between``: a time, asked before each sleep, at which something is due
before the next deadline (the controller's fail-safe 0 V, ``stale_timeout`` after the last
state). The thread then wakes at that time too and runs it; nothing else wakes it, so a loop
whose between-time never falls before its next deadline costs nothing for it.
"""
from __future__ import annotations

import os
import threading
import time
from typing import Callable

from ipc_control.loop.stats import DeadlineGrid, LoopStats

# The step gets the cycle's start time (s, monotonic) and does the cycle's work.
Step = Callable[[float], None]


class Between:
    """What a loop runs between its cycles: ``step(now)`` once the clock reaches ``due()``."""

    def __init__(self, due: Callable[[], float | None], step: Step) -> None:
        self.due = due    # the loop-clock time something is due, None if nothing is
        self.step = step


def set_fifo_priority(priority: int, thread_ids: tuple[int, ...] = (0,)) -> str:
    """
    Give threads (default: the calling one) SCHED_FIFO at ``priority`` if the system allows.

    Linux applies the policy per thread (0 = the caller). Returns a sentence for the log; the
    word 'refused' in it means the threads kept normal scheduling.
    """
    if priority <= 0:
        return 'normal scheduling (priority 0)'
    try:
        for thread_id in thread_ids:
            try:
                os.sched_setscheduler(thread_id, os.SCHED_FIFO, os.sched_param(priority))
            except ProcessLookupError:
                continue  # the thread ended meanwhile
    except (OSError, AttributeError) as err:
        return (f'normal scheduling: SCHED_FIFO {priority} refused ({err}); needs root or '
                'CAP_SYS_NICE')
    return f'SCHED_FIFO priority {priority}'


class PeriodicLoop:
    """Run ``step`` every ``period_s`` seconds in its own thread until ``stop()``."""

    def __init__(self, period_s: float, step: Step, stats: LoopStats,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 realtime_priority: int = 0, between: Between | None = None) -> None:
        self._period_s = period_s
        self._between = between
        self._priority = realtime_priority
        self._started = threading.Event()
        self.scheduling = 'not started'
        self._step = step
        self._stats = stats
        self._clock = clock
        self._sleep = sleep
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, timeout: float = 1.0) -> str:
        """Start the loop thread (a daemon); return how it is scheduled, for the log."""
        self._thread = threading.Thread(target=self._run, name='control_loop', daemon=True)
        self._thread.start()
        self._started.wait(timeout)
        return self.scheduling

    def _set_scheduling(self) -> None:
        self.scheduling = set_fifo_priority(self._priority)

    def stop(self, timeout: float = 1.0) -> None:
        """Ask the loop to end after its current cycle and wait for it."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)

    def is_running(self) -> bool:
        """Return True while the loop thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def run_cycles(self, count: int) -> None:
        """Run ``count`` cycles in the calling thread (for tests and benchmarks)."""
        grid = DeadlineGrid(self._period_s, self._clock() + self._period_s)
        for _ in range(count):
            self._one_cycle(grid)

    def _run(self) -> None:
        self._set_scheduling()
        self._started.set()
        grid = DeadlineGrid(self._period_s, self._clock() + self._period_s)
        while not self._stop.is_set():
            self._one_cycle(grid)

    def _one_cycle(self, grid: DeadlineGrid) -> None:
        deadline = grid.next_deadline
        if self._between is not None:
            self._run_between(self._between, deadline)
        delay = deadline - self._clock()
        if delay > 0.0:
            self._sleep(delay)
        started = self._clock()
        scheduled, skipped = grid.next_slot(started)
        self._step(started)
        self._stats.record(scheduled, started, self._clock() - started, skipped)

    def _run_between(self, between: Between, deadline: float) -> None:
        """Run what falls due before ``deadline``, each at its time (not a cycle: no stats)."""
        last: float | None = None
        while (due := between.due()) is not None and due < deadline:
            if last is not None and due <= last:
                return  # its step did not move it on: wait for the cycle, never spin
            last = due
            delay = due - self._clock()
            if delay > 0.0:
                self._sleep(delay)
            between.step(self._clock())
