"""
Wall-clock pacing of simulation time, and the rates a run achieved. No ROS.

``Pacer`` turns a sim time into the monotonic wall time at which it is due for a real-time
factor: deadlines come from one anchor (``wall0 + (sim - sim0) / factor``), so rounding and
late wake-ups never add up to drift. A period that starts more than one period late is a
deadline miss, and the schedule then restarts from now: the plant slips (sim time runs slower
than wall time for that period) instead of integrating a backlog of several control periods
with no new command in between, which is what drops a balancing robot on a busy machine.
The achieved real-time factor (``RateWindow``) shows how much it slipped.

``RateWindow`` measures, over a wall-time window, how fast states went out and how much sim
time passed per wall second (the real-time factor achieved).
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass
import sys
import time
from typing import Callable

from ipc_lmi.errors import ConfigError

Clock = Callable[[], float]

PR_SET_TIMERSLACK = 29   # <linux/prctl.h>
TIMER_SLACK_NS = 1       # the kernel's default is 50 us


def precise_timers() -> bool:
    """
    Let this thread's timed waits end on time, and those of the threads it starts (Linux).

    By default the kernel may end a timed wait up to 50 us late to group wake-ups: every
    wait of the loop (the executor's ``spin_once`` with a timeout, a deadline) paid that,
    and a poll with timeout 0 cost about 75-100 us of wall time instead of 5. Returns whether
    it took effect (False elsewhere than Linux).
    """
    if not sys.platform.startswith('linux'):
        return False
    try:
        return ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, TIMER_SLACK_NS,
                                                       0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


class Pacer:
    """Deadlines of sim times at a real-time factor on a monotonic clock."""

    def __init__(self, clock: Clock = time.monotonic) -> None:
        self._clock = clock
        self._factor = 1.0
        self._wall0 = clock()
        self._sim0 = 0.0

    @property
    def factor(self) -> float:
        """Sim seconds per wall second."""
        return self._factor

    def start(self, factor: float, sim_time: float) -> None:
        """Restart the schedule: ``sim_time`` is due now, then ``factor`` sim s per wall s."""
        if not factor > 0.0:
            raise ConfigError(f'a pacing factor must be > 0, got {factor!r}')
        self._factor = factor
        self._wall0 = self._clock()
        self._sim0 = sim_time

    def deadline(self, sim_time: float) -> float:
        """Return the wall time at which ``sim_time`` is due."""
        return self._wall0 + (sim_time - self._sim0) / self._factor

    def check(self, sim_time: float, period: float) -> bool:
        """
        Return True if ``sim_time`` starts more than one period (wall) after it was due.

        A late period also restarts the schedule from now (the plant slips): at most one
        control period of sim time is ever due at once.
        """
        late = self._clock() - self.deadline(sim_time) > period / self._factor
        if late:
            self.start(self._factor, sim_time)
        return late


@dataclass(frozen=True)
class Rates:
    """What a window measured."""

    publish_rate_hz: float
    real_time_factor: float
    wall_seconds: float


class RateWindow:
    """Counts published states and sim time against wall time since the last ``take``."""

    def __init__(self, clock: Clock = time.monotonic) -> None:
        self._clock = clock
        self._wall0 = clock()
        self._sim0 = 0.0
        self._sim = 0.0
        self._count = 0

    def restart(self, sim_time: float) -> None:
        """Start a new window at ``sim_time``."""
        self._wall0 = self._clock()
        self._sim0 = self._sim = sim_time
        self._count = 0

    def tick(self, sim_time: float) -> None:
        """Record one published state at ``sim_time``."""
        self._count += 1
        self._sim = sim_time

    def elapsed(self) -> float:
        """Wall seconds since the window started."""
        return self._clock() - self._wall0

    def take(self) -> Rates:
        """Return the window's rates and start a new window."""
        wall = max(self.elapsed(), 1e-9)
        rates = Rates(self._count / wall, (self._sim - self._sim0) / wall, wall)
        self.restart(self._sim)
        return rates
